//! The record kinds a shard holds: each kind's name (the `kind` metadata value), MCAP topic,
//! schema name and Rust type, in one place; [`AnyRecord`] is a record decoded by its kind.

use crate::fields::{FieldSchema, Fields};
use crate::{ClothExampleRecord, MpmExampleRecord, ObjectRecord, Record, RigidExampleRecord};

/// A record kind of the shard format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    /// One object at one scale ([`ObjectRecord`]).
    Object,
    /// One labelled grasp of one object at one scale by one hand ([`RigidExampleRecord`]).
    RigidExample,
    /// One push of one 3D deformable body ([`MpmExampleRecord`]).
    MpmExample,
    /// One drag or fold of one garment ([`ClothExampleRecord`]).
    ClothExample,
}

impl Kind {
    /// Every kind, in the order SCHEMA.md lists them.
    pub const ALL: [Kind; 4] = [Kind::Object, Kind::RigidExample, Kind::MpmExample, Kind::ClothExample];

    /// The `kind` metadata value of its records.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Object => "object",
            Kind::RigidExample => "rigid_example",
            Kind::MpmExample => "mpm_example",
            Kind::ClothExample => "cloth_example",
        }
    }

    /// The MCAP topic its records are written on. The rigid topic kept its first name,
    /// `/examples`: it is part of the v1 format that readers already index.
    pub fn topic(self) -> &'static str {
        match self {
            Kind::Object => "/objects",
            Kind::RigidExample => "/examples",
            Kind::MpmExample => "/mpm_examples",
            Kind::ClothExample => "/cloth_examples",
        }
    }

    /// The MCAP schema name of its channel.
    pub fn schema(self) -> &'static str {
        match self {
            Kind::Object => "contactforge.ObjectRecord.v1",
            Kind::RigidExample => "contactforge.RigidExample.v1",
            Kind::MpmExample => "contactforge.MpmExample.v1",
            Kind::ClothExample => "contactforge.ClothExample.v1",
        }
    }

    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == name)
    }

    pub fn from_topic(topic: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.topic() == topic)
    }

    /// The kind a record says it is (its `kind` metadata).
    pub fn of(record: &Record) -> Option<Kind> {
        record.meta.get("kind").and_then(|k| Kind::from_name(k))
    }

    /// What its records store, field by field.
    pub fn fields(self) -> Vec<FieldSchema> {
        match self {
            Kind::Object => ObjectRecord::fields_schema(),
            Kind::RigidExample => RigidExampleRecord::fields_schema(),
            Kind::MpmExample => MpmExampleRecord::fields_schema(),
            Kind::ClothExample => ClothExampleRecord::fields_schema(),
        }
    }

    /// Whether it is one of the example kinds (what training reads), not an object.
    pub fn is_example(self) -> bool {
        self != Kind::Object
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A record decoded into the type of its kind.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyRecord {
    Object(ObjectRecord),
    RigidExample(RigidExampleRecord),
    MpmExample(MpmExampleRecord),
    ClothExample(ClothExampleRecord),
}

impl AnyRecord {
    /// Decodes a record by its `kind` metadata.
    pub fn decode(record: &Record) -> anyhow::Result<AnyRecord> {
        let kind = Kind::of(record)
            .ok_or_else(|| anyhow::anyhow!("record has no known kind (metadata `kind` = {:?})", record.meta.get("kind")))?;
        Ok(match kind {
            Kind::Object => AnyRecord::Object(ObjectRecord::from_record(record)?),
            Kind::RigidExample => AnyRecord::RigidExample(RigidExampleRecord::from_record(record)?),
            Kind::MpmExample => AnyRecord::MpmExample(MpmExampleRecord::from_record(record)?),
            Kind::ClothExample => AnyRecord::ClothExample(ClothExampleRecord::from_record(record)?),
        })
    }

    pub fn kind(&self) -> Kind {
        match self {
            AnyRecord::Object(_) => Kind::Object,
            AnyRecord::RigidExample(_) => Kind::RigidExample,
            AnyRecord::MpmExample(_) => Kind::MpmExample,
            AnyRecord::ClothExample(_) => Kind::ClothExample,
        }
    }

    pub fn to_record(&self) -> Record {
        match self {
            AnyRecord::Object(r) => r.to_record(),
            AnyRecord::RigidExample(r) => r.to_record(),
            AnyRecord::MpmExample(r) => r.to_record(),
            AnyRecord::ClothExample(r) => r.to_record(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every schema name and SCHEMA.md's title carry `SCHEMA_VERSION`.
    #[test]
    fn schema_names_carry_the_schema_version() {
        let v = format!(".v{}", crate::SCHEMA_VERSION);
        for k in Kind::ALL {
            assert!(k.schema().ends_with(&v), "{}", k.schema());
        }
        assert!(crate::HAND_MEDIA_TYPE.ends_with(&v));
        assert!(include_str!("../SCHEMA.md").starts_with(&format!("# contactforge shard schema (v{})", crate::SCHEMA_VERSION)));
    }
}
