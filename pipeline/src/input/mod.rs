//! What a run reads: the recipe, its sources, hand configs and their URDFs, URDF articulated
//! objects, and mesh files (through embedded Python).

pub mod hands;
pub mod python;
pub mod recipe;
pub mod sources;
pub mod urdf_objects;
