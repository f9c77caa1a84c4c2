//! The run directory `<run>/`: the shard layout, the content-addressed cache, the run manifest
//! and event logs, the lock and atomic writes.

pub mod atomic;
pub mod cache;
pub mod layout;
pub mod manifest;
