//! The on-disk format of contactforge, and nothing else knows it.
//!
//! A shard is an MCAP file. Each record is one MCAP message whose payload is a safetensors
//! buffer ([`tensors`]); [`object`] maps the object record to and from it; [`mcap_io`] writes and
//! reads shards. The full schema is in `shards/SCHEMA.md`.

pub mod mcap_io;
pub mod object;
pub mod tensors;

pub use mcap_io::{ShardMeta, ShardReader, ShardWriter};
pub use object::ObjectRecord;
pub use tensors::{Record, Tensor};

/// Topic and schema of object records.
pub const OBJECT_TOPIC: &str = "/objects";
pub const OBJECT_SCHEMA: &str = "contactforge.ObjectRecord.v1";
/// Payload encoding of every record channel.
pub const MESSAGE_ENCODING: &str = "safetensors";
/// Name of the metadata record carried by every shard.
pub const METADATA_NAME: &str = "contactforge.shard";
