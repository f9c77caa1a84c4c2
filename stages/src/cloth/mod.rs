//! Cloth (2D deformables): projective dynamics with stretch, bending and exact attachments, a
//! ground plane with Coulomb friction, and self-collision with a thickness; garments from meshes
//! or procedural outlines; drag and fold labels.
//!
//! Lengths are in DiffCloth's units ("du"): its garment assets are about 10 across (the T-shirt
//! is 10.5 × 11.4 × 5.7) and the parameter ranges we sample (density 0.05-0.52, stretch
//! 50-3000, bend 0-120) were tuned at that scale, so simulating at it keeps their meaning.
//! Bending energy is scale-free while gravity's work grows with the cube of the size, so the same
//! bend stiffness on a garment ten times smaller would behave like cardboard.
//!
//! State is f64 throughout and every loop runs in a fixed order on one thread (examples run in
//! parallel one level up), so a seed gives the same bytes on any number of threads.

mod collision;
mod decimate;
pub mod garment;
pub mod labels;
mod mesh;
mod sim;
mod solver;

/// The simulator's vector type (f64).
pub type V3 = nalgebra::Vector3<f64>;

pub use collision::Plane;
pub use mesh::{ClothMesh, ClothMeshError, Edge};
pub use sim::{ClothSim, Settings, StepStats, Unstable};
pub use solver::Fabric;
