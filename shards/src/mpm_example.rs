//! 3D deformable example records (one push of one MLS-MPM body). See SCHEMA.md for every field.

use crate::fields::{Array, Flag, List, Rows, Scalar, Text};
use crate::tensors::displacements;

crate::record! {
    /// One push of one MLS-MPM body, from its settled state to the target.
    pub struct MpmExampleRecord in "mpm_example" {
        /// `mpm-<object id>` for recipe objects, `rope-<i>` for procedural ropes.
        body_id: String => Text,
        source: String => Text,
        example_index: u32 => Text,
        seed: u64 => Text,
        settle_steps: u64 => Text,
        steps: u64 => Text,
        /// Tracked surface cloud after settling on the ground, in the simulation domain (unit cube).
        points: Vec<[f32; 3]> => Rows,
        /// Inward normals of the cloud at rest (before settling).
        normals: Vec<[f32; 3]> => Rows,
        cluster_ids: Vec<u16> => List,
        target_points: Vec<[f32; 3]> => Rows,
        heatmap: Vec<f32> => List,
        force_map: Vec<[f32; 3]> => Rows,
        pushed_cluster: u32 => Scalar,
        force: [f64; 3] => Array,
        push_duration: f64 => Scalar,
        pushed_particles: u32 => Scalar,
        youngs: f64 => Scalar,
        poisson: f64 => Scalar,
        density: f64 => Scalar,
        /// 0 for elastic bodies.
        yield_stress: f64 => Scalar,
        friction: f64 => Scalar,
        dt: f64 => Scalar,
        duration: f64 => Scalar,
        at_rest: bool => Flag,
        particles: u32 => Scalar,
        particle_volume: f64 => Scalar,
        grid: u32 => Scalar,
        ground: f64 => Scalar,
        damping: f64 => Scalar,
        /// Grid velocity damping once the push has ended (1/s).
        relax_damping: f64 => Scalar,
        /// Rolling resistance coefficient of the ground.
        rolling_resistance: f64 => Scalar,
        gravity: [f64; 3] => Array,
        /// Body frame -> domain: x = scale * x_body + offset.
        body_scale: f64 => Scalar,
        body_offset: [f64; 3] => Array,
    }
    derived { target_motion: Vec<[f32; 3]> => Rows = |r: &MpmExampleRecord| displacements(&r.points, &r.target_points) }
}
