//! Normalization into the unit box and the similarity that maps source coordinates to it.

use crate::mesh::{scale, sub, TriMesh, Vec3};
use serde::{Deserialize, Serialize};

/// `p_normalized = (p_source - center) * factor`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    /// Centre of the source bounding box.
    pub center: Vec3,
    /// Scale to the unit box.
    pub factor: f64,
}

impl Similarity {
    /// `p` in the normalized frame.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        scale(sub(p, self.center), self.factor)
    }
}

/// Centre the bounding box at the origin and scale its longest edge to 1.
pub fn unit_box(mesh: &TriMesh) -> (TriMesh, Similarity) {
    let (lo, hi) = mesh.bounds().expect("validated meshes have vertices");
    let center = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
    let longest = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let sim = Similarity { center, factor: 1.0 / longest };
    (mesh.transformed(|p| sim.apply(p)), sim)
}
