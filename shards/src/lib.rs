//! The on-disk format of contactforge, and nothing else knows it.
//!
//! A shard is an MCAP file. Each record is one MCAP message whose payload is a safetensors
//! buffer ([`tensors`]); [`object`] and [`example`] map the record kinds to and from it (hands
//! travel as attachments); [`mcap_io`] writes and reads shards. The full schema is in `shards/SCHEMA.md`.

pub mod cloth;
pub mod deformable;
pub mod example;
pub mod foxglove;
mod lz4_frame;
pub mod mcap_io;
pub mod object;
pub mod tensors;

pub use cloth::ClothExampleRecord;
pub use deformable::MpmExampleRecord;
pub use example::{ExampleRecord, HandRecord};
pub use mcap_io::{ShardMeta, ShardReader, ShardWriter};
pub use object::{ArticulationRecord, ObjectRecord};
pub use tensors::{Layout, Record, Tensor};

/// Topic and schema of object records.
pub const OBJECT_TOPIC: &str = "/objects";
pub const OBJECT_SCHEMA: &str = "contactforge.ObjectRecord.v1";
/// Topic and schema of rigid example records.
pub const EXAMPLE_TOPIC: &str = "/examples";
pub const EXAMPLE_SCHEMA: &str = "contactforge.RigidExample.v1";
/// Topic and schema of 3D deformable (MLS-MPM) example records.
pub const MPM_EXAMPLE_TOPIC: &str = "/mpm_examples";
pub const MPM_EXAMPLE_SCHEMA: &str = "contactforge.MpmExample.v1";
/// Topic and schema of cloth example records.
pub const CLOTH_EXAMPLE_TOPIC: &str = "/cloth_examples";
pub const CLOTH_EXAMPLE_SCHEMA: &str = "contactforge.ClothExample.v1";
/// Hands are attachments named `hands/<name>` with this media type.
pub const HAND_MEDIA_TYPE: &str = "application/x-safetensors; schema=contactforge.Hand.v1";
/// Payload encoding of every record channel.
pub const MESSAGE_ENCODING: &str = "safetensors";
/// Name of the metadata record carried by every shard.
pub const METADATA_NAME: &str = "contactforge.shard";
