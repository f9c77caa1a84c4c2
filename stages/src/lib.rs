//! Pure computation stages of contactforge.
//!
//! Every stage is a function from typed inputs to typed outputs with an explicit seed where it
//! draws random numbers. Stages never decide where data lives: reading source files, caching and
//! scheduling belong to the `contactforge` pipeline crate.
//!
//! The stage graph, and where each stage's entry point is:
//!
//! | stage | entry point | output |
//! |---|---|---|
//! | objects: check, normalize, remesh, recentre | [`object::prepare`] | [`Prepared`] |
//! | convex decomposition (CoACD) | [`decompose::decompose`] | convex pieces |
//! | oriented cloud and regions | [`object::cloud`] | [`Cloud`] |
//! | the label scene at one size | [`object::label_scene`] | [`Scene`] |
//! | a hand from its config and URDF | [`HandModel::build`] | [`HandModel`] |
//! | rigid and articulated labels | [`rigid::generate`], then [`rigid::dense`] | [`Grasp`] |
//! | recovery from a heatmap | [`refine::recover::recover`] (NMS, [`refine::seat::seat_each`], [`refine::optimize::refine`]), judged by [`refine::physics::check`] | [`Refined`] |
//! | 3D deformables (MLS-MPM) | [`mpm::labels::body`], then [`mpm::labels::generate`] | [`MpmLabels`] |
//! | cloth | [`cloth::garment::prepare`], [`cloth::labels::Garment::new`], then [`cloth::labels::generate`] | [`ClothLabels`] |
//!
//! Every object draws its random numbers from an [`ObjectSeeds`] tree (recipe seed and object
//! id), and every `*Params` checks itself (`validate`, failing with a [`params::ParamError`]
//! that names the key). `examples/` holds three short programs that run stages end to end.

#![warn(missing_docs)]

pub mod articulated;
pub mod cloth;
pub mod deadline;
pub mod decompose;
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
pub mod rigid;
pub mod seed;
pub mod surface;
pub mod validate;

pub use cloth::labels::ClothLabels;
pub use deadline::{Deadline, TimedOut};
pub use hand::spec::HandSpec;
pub use hand::HandModel;
pub use mesh::TriMesh;
pub use mpm::labels::MpmLabels;
pub use object::{Cloud, ObjectSeeds, Prepared};
pub use refine::optimize::{RefineParams, Refined};
pub use rigid::scene::Scene;
pub use rigid::{Grasp, LabelParams};
