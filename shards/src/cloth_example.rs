//! Cloth example records (one drag or fold of one garment). See SCHEMA.md for every field.

use crate::fields::{Array, Flag, List, Rows, Scalar, Text};
use crate::tensors::displacements;

crate::record! {
    /// One drag or fold of one garment.
    pub struct ClothExampleRecord in "cloth_example" {
        /// `cloth-<name>` for garment files, `cloth-<outline>-<i>` for procedural outlines.
        garment_id: String => Text,
        source: String => Text,
        example_index: u32 => Text,
        seed: u64 => Text,
        /// `drag` or `fold`.
        motion: String => Text,
        steps: u64 => Text,
        /// Tracked surface cloud on the garment lying flat, in DiffCloth length units (du).
        points: Vec<[f32; 3]> => Rows,
        target_points: Vec<[f32; 3]> => Rows,
        /// Contact heatmap: 1 at the grasp points, Gaussian falloff.
        heatmap: Vec<f32> => List,
        /// Per point: the motion of its nearest grasp, scaled by the heatmap.
        motion_map: Vec<[f32; 3]> => Rows,
        /// Cloud points nearest the grasped vertices, the vertices, and each grasp's motion (du).
        grasp_points: Vec<u32> => List,
        grasp_vertices: Vec<u32> => List,
        grasp_motion: Vec<[f32; 3]> => Rows,
        density: f64 => Scalar,
        stretch: f64 => Scalar,
        bend: f64 => Scalar,
        friction: f64 => Scalar,
        dt: f64 => Scalar,
        thickness: f64 => Scalar,
        duration: f64 => Scalar,
        at_rest: bool => Flag,
        vertices: u32 => Scalar,
        triangles: u32 => Scalar,
        /// Longest side of the garment lying flat (du); `2 / garment_size` scales a cloud into the
        /// 2-unit cube of the paper's cloth metrics.
        garment_size: f64 => Scalar,
        gravity: [f64; 3] => Array,
    }
    derived {
        // Lengths are in DiffCloth's units, always.
        length_unit: String => Text = |_: &ClothExampleRecord| "du".to_string(),
        target_motion: Vec<[f32; 3]> => Rows = |r: &ClothExampleRecord| displacements(&r.points, &r.target_points),
    }
}
