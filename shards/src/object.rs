//! The object record: one per (object, scale). See SCHEMA.md for every field.

use crate::fields::{Array, List, Matrix3, Nested, OptionalList, Rows, Scalar, Text};

crate::record! {
    /// One object at one scale: its cloud, mesh, convex pieces and mass properties.
    pub struct ObjectRecord in "object" {
        object_id: String => Text,
        /// Source file (as the recipe named it) or `procedural:<name>`.
        source: String => Text,
        /// sha256 of the source file bytes (or of the procedural description).
        source_hash: String => Text,
        /// sha256 of the remeshed unit-box mesh the record was derived from.
        mesh_hash: String => Text,
        remesh_route: String => Text,
        seed: u64 => Text,
        scale_index: u32 => Text,
        /// Longest bounding-box edge of the object, metres.
        scale_m: f64 => Scalar,
        density: f64 => Scalar,
        mass_kg: f64 => Scalar,
        volume_m3: f64 => Scalar,
        /// Inertia about the centre of mass (the origin), kg m^2, row-major 3x3.
        inertia: [f64; 9] => Matrix3,
        /// `p_object = ((p_source - norm_center) * norm_factor - com_unit) * scale_m`.
        norm_center: [f64; 3] => Array,
        norm_factor: f64 => Scalar,
        com_unit: [f64; 3] => Array,
        points: Vec<[f32; 3]> => Rows,
        /// Unit normals pointing into the object.
        normals: Vec<[f32; 3]> => Rows,
        region_ids: Vec<u16> => List,
        /// Per point: 1 where it lies on a feature too thin for the inward step, whose step is
        /// therefore not vouched for; absent (empty) when every point's step holds.
        thin_points: Vec<u8> => OptionalList,
        mesh_vertices: Vec<[f32; 3]> => Rows,
        mesh_faces: Vec<[u32; 3]> => Rows,
        /// Convex pieces, concatenated; piece i owns vertices `piece_vertex_start[i]..[i+1]` and
        /// faces `piece_face_start[i]..[i+1]` (face indices are local to the piece).
        piece_vertices: Vec<[f32; 3]> => Rows,
        piece_faces: Vec<[u32; 3]> => Rows,
        piece_vertex_start: Vec<u32> => List,
        piece_face_start: Vec<u32> => List,
        /// Objects with one joint: a fixed base and a moving part.
        articulation: Option<ArticulationRecord> => Nested,
    }
}

crate::record! {
    /// The joint of an articulated object and its moving part, stored with the object record.
    pub struct ArticulationRecord {
        /// `revolute` or `prismatic`.
        joint_kind: String => Text,
        joint_axis: [f64; 3] => Array,
        joint_origin: [f64; 3] => Array,
        /// rad for revolute joints, m for prismatic ones.
        joint_range: [f64; 2] => Array,
        /// What the joint sees: the part's moment of inertia about the axis (kg m^2), or its mass.
        joint_inertia: f64 => Scalar,
        part_mass_kg: f64 => Scalar,
        part_com: [f64; 3] => Array,
        /// About the part's centre of mass, kg m^2, row-major.
        part_inertia: [f64; 9] => Matrix3,
        /// Per cloud point: 1 on the moving part, 0 on the base.
        part_ids: Vec<u8> => List,
    }
}
