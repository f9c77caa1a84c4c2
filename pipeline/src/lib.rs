//! contactforge's pipeline: recipes and inputs, the run (stage graph per item, cache, resume,
//! parallelism, shards), tools over finished shards, and benchmarks. The `contactforge` binary
//! (`main.rs`) is its command line.

pub mod bench;
pub mod input;
pub mod kinds;
pub mod measure;
pub mod run;
pub mod rundir;
pub mod tools;
