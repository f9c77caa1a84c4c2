//! The on-disk format of contactforge, and nothing else knows it.
//!
//! A shard is an MCAP file. Each record is one MCAP message whose payload is a safetensors
//! buffer ([`tensors`]). A record kind ([`Kind`]: name, topic, schema) is one module named after
//! it ([`object`], [`rigid_example`], [`mpm_example`], [`cloth_example`]; hands travel as
//! attachments, [`hand`]) whose fields are declared once with [`record!`] ([`fields`]: codecs
//! and the declared schema, which a test holds to `shards/SCHEMA.md`); [`mcap_io`] writes and
//! reads shards.

pub mod cloth_example;
pub mod fields;
pub mod foxglove;
pub mod hand;
mod kind;
mod lz4_frame;
pub mod mcap_io;
pub mod mpm_example;
pub mod object;
pub mod rigid_example;
pub mod tensors;

pub use cloth_example::ClothExampleRecord;
pub use hand::HandRecord;
pub use kind::{AnyRecord, Kind};
pub use mcap_io::{ChunkCompression, ShardMeta, ShardReader, ShardWriter};
pub use mpm_example::MpmExampleRecord;
pub use object::{ArticulationRecord, ObjectRecord};
pub use rigid_example::RigidExampleRecord;
pub use tensors::{Layout, Record, Tensor};

/// The shard schema's version: the `v1` of every record schema name (`contactforge.RigidExample.v1`)
/// and of SCHEMA.md's title. Readers print it next to their own version.
pub const SCHEMA_VERSION: u32 = 1;
/// Hands are attachments named `hands/<name>` with this media type.
pub const HAND_MEDIA_TYPE: &str = "application/x-safetensors; schema=contactforge.Hand.v1";
/// Payload encoding of every record channel.
pub const MESSAGE_ENCODING: &str = "safetensors";
/// Name of the metadata record carried by every shard.
pub const METADATA_NAME: &str = "contactforge.shard";
