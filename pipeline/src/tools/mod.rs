//! Commands over finished shards and runs: `inspect` (+ `render`), `report` (+ `svg`),
//! `export` (ManiFM layout, `parquet.rs`: Parquet datasets), `validate` and `refine`.

pub mod export;
pub mod inspect;
pub mod parquet;
pub mod refine;
pub mod render;
pub mod report;
pub mod svg;
pub mod validate;
