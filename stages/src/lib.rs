//! Pure computation stages of contactforge.
//!
//! Every stage is a function from typed inputs to typed outputs with an explicit seed where it
//! draws random numbers. Stages never decide where data lives: reading source files, caching and
//! scheduling belong to the `contactforge` pipeline crate.

#![warn(missing_docs)]

pub mod articulated;
pub mod cloth;
pub mod decompose;
pub mod grasp;
pub mod hand;
pub mod mass;
pub mod mesh;
pub mod mpm;
pub mod normalize;
pub mod object;
pub mod params;
pub mod procedural;
pub mod py;
pub mod refine;
pub mod regions;
pub mod remesh;
pub mod seed;
pub mod surface;
pub mod validate;

pub use mesh::TriMesh;
