//! 3D deformable simulation: MLS-MPM with quadratic B-splines and APIC transfers over a blocked
//! grid on the unit cube, fixed-corotated elasticity with optional von Mises plasticity.
//!
//! State is f32 (build with the `mpm-f64` feature for f64). Every parallel loop writes disjoint
//! data or adds in a fixed order, so a seed gives the same bytes on any number of threads.

pub mod fill;
mod grid;
pub mod labels;
mod material;
mod resistance;
mod sim;
mod svd;

#[cfg(not(feature = "mpm-f64"))]
/// The simulator's float (f32, or f64 with the `mpm-f64` feature).
pub type Real = f32;
#[cfg(feature = "mpm-f64")]
/// The simulator's float (f64: the `mpm-f64` feature is on).
pub type Real = f64;

/// The simulator's vector type.
pub type Vec3 = nalgebra::Vector3<Real>;
pub(crate) type Mat3 = nalgebra::Matrix3<Real>;

pub use material::Material;

/// Why a deformable body, its simulation or one of its pushes could not be made.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MpmError {
    #[error(transparent)]
    Param(#[from] crate::params::ParamError),
    /// The body mesh cannot be filled with particles (no volume, no inside).
    #[error("{0}")]
    Body(String),
    /// The simulation cannot start: no stable time step, a particle outside the domain.
    #[error("{0}")]
    Setup(String),
    /// The simulation stopped early in `phase`.
    #[error("{phase}: {source}")]
    Unstable { phase: &'static str, source: Unstable },
    /// A push outran the grid at every step size tried.
    #[error("{0}")]
    Push(String),
}
pub use grid::Grid;
pub(crate) use sim::PushProfile;
pub use sim::{Fixed, Particle, Push, Settings, Simulation, StepStats, Unstable};
