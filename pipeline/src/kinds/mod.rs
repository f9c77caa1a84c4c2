//! The kinds of data a run makes, each a cached job per item: objects (the object stage graph
//! and its CoACD worker process) with their rigid labels, deformable bodies (MLS-MPM) and
//! garments (cloth), and how each becomes shard records.

pub mod cloth;
pub mod coacd_worker;
pub mod deformables;
pub mod labels;
pub mod objects;
