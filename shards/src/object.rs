//! The object record: one per (object, scale). See SCHEMA.md for every field.

use crate::tensors::{Record, Tensor};
use anyhow::Context;

#[derive(Clone, Debug, PartialEq)]
pub struct ObjectRecord {
    pub object_id: String,
    /// Source file (as the recipe named it) or `procedural:<name>`.
    pub source: String,
    /// sha256 of the source file bytes (or of the procedural description).
    pub source_hash: String,
    /// sha256 of the remeshed unit-box mesh the record was derived from.
    pub mesh_hash: String,
    pub remesh_route: String,
    pub seed: u64,
    pub scale_index: u32,
    /// Longest bounding-box edge of the object, metres.
    pub scale_m: f64,
    pub density: f64,
    pub mass_kg: f64,
    pub volume_m3: f64,
    /// Inertia about the centre of mass (the origin), kg m^2, row-major 3x3.
    pub inertia: [f64; 9],
    /// `p_object = ((p_source - norm_center) * norm_factor - com_unit) * scale_m`.
    pub norm_center: [f64; 3],
    pub norm_factor: f64,
    pub com_unit: [f64; 3],
    pub points: Vec<[f32; 3]>,
    /// Unit normals pointing into the object.
    pub normals: Vec<[f32; 3]>,
    pub region_ids: Vec<u16>,
    pub mesh_vertices: Vec<[f32; 3]>,
    pub mesh_faces: Vec<[u32; 3]>,
    /// Convex pieces, concatenated; piece i owns vertices `piece_vertex_start[i]..[i+1]` and
    /// faces `piece_face_start[i]..[i+1]` (face indices are local to the piece).
    pub piece_vertices: Vec<[f32; 3]>,
    pub piece_faces: Vec<[u32; 3]>,
    pub piece_vertex_start: Vec<u32>,
    pub piece_face_start: Vec<u32>,
    /// Objects with one joint: a fixed base and a moving part.
    pub articulation: Option<ArticulationRecord>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ArticulationRecord {
    /// `revolute` or `prismatic`.
    pub joint_kind: String,
    pub joint_axis: [f64; 3],
    pub joint_origin: [f64; 3],
    /// rad for revolute joints, m for prismatic ones.
    pub joint_range: [f64; 2],
    /// What the joint sees: the part's moment of inertia about the axis (kg m^2), or its mass.
    pub joint_inertia: f64,
    pub part_mass_kg: f64,
    pub part_com: [f64; 3],
    /// About the part's centre of mass, kg m^2, row-major.
    pub part_inertia: [f64; 9],
    /// Per cloud point: 1 on the moving part, 0 on the base.
    pub part_ids: Vec<u8>,
}

fn rows3<T: Copy>(v: &[T]) -> Vec<[T; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

impl ObjectRecord {
    pub fn to_record(&self) -> Record {
        let mut r = Record::default();
        let mut meta = |k: &str, v: String| {
            r.meta.insert(k.to_string(), v);
        };
        meta("kind", "object".into());
        meta("object_id", self.object_id.clone());
        meta("source", self.source.clone());
        meta("source_hash", self.source_hash.clone());
        meta("mesh_hash", self.mesh_hash.clone());
        meta("remesh_route", self.remesh_route.clone());
        meta("seed", self.seed.to_string());
        meta("scale_index", self.scale_index.to_string());
        let t = &mut r.tensors;
        let mut put = |k: &str, v: Tensor| {
            t.insert(k.to_string(), v);
        };
        put("scale_m", Tensor::f64(vec![], [self.scale_m]));
        put("density", Tensor::f64(vec![], [self.density]));
        put("mass_kg", Tensor::f64(vec![], [self.mass_kg]));
        put("volume_m3", Tensor::f64(vec![], [self.volume_m3]));
        put("inertia", Tensor::f64(vec![3, 3], self.inertia));
        put("norm_center", Tensor::f64(vec![3], self.norm_center));
        put("norm_factor", Tensor::f64(vec![], [self.norm_factor]));
        put("com_unit", Tensor::f64(vec![3], self.com_unit));
        put("points", Tensor::f32(vec![self.points.len(), 3], self.points.iter().flatten().copied()));
        put("normals", Tensor::f32(vec![self.normals.len(), 3], self.normals.iter().flatten().copied()));
        put("region_ids", Tensor::u16(vec![self.region_ids.len()], self.region_ids.iter().copied()));
        put("mesh_vertices", Tensor::f32(vec![self.mesh_vertices.len(), 3], self.mesh_vertices.iter().flatten().copied()));
        put("mesh_faces", Tensor::u32(vec![self.mesh_faces.len(), 3], self.mesh_faces.iter().flatten().copied()));
        put("piece_vertices", Tensor::f32(vec![self.piece_vertices.len(), 3], self.piece_vertices.iter().flatten().copied()));
        put("piece_faces", Tensor::u32(vec![self.piece_faces.len(), 3], self.piece_faces.iter().flatten().copied()));
        put("piece_vertex_start", Tensor::u32(vec![self.piece_vertex_start.len()], self.piece_vertex_start.iter().copied()));
        put("piece_face_start", Tensor::u32(vec![self.piece_face_start.len()], self.piece_face_start.iter().copied()));
        if let Some(a) = &self.articulation {
            put("joint_axis", Tensor::f64(vec![3], a.joint_axis));
            put("joint_origin", Tensor::f64(vec![3], a.joint_origin));
            put("joint_range", Tensor::f64(vec![2], a.joint_range));
            put("joint_inertia", Tensor::f64(vec![], [a.joint_inertia]));
            put("part_mass_kg", Tensor::f64(vec![], [a.part_mass_kg]));
            put("part_com", Tensor::f64(vec![3], a.part_com));
            put("part_inertia", Tensor::f64(vec![3, 3], a.part_inertia));
            put("part_ids", Tensor::u8(vec![a.part_ids.len()], a.part_ids.iter().copied()));
            r.meta.insert("joint_kind".into(), a.joint_kind.clone());
        }
        r
    }

    pub fn from_record(r: &Record) -> anyhow::Result<ObjectRecord> {
        let scalar = |k: &str| -> anyhow::Result<f64> { r.tensor(k)?.as_f64()?.first().copied().with_context(|| format!("{k} is empty")) };
        let arr3 = |k: &str| -> anyhow::Result<[f64; 3]> {
            r.tensor(k)?.as_f64()?.try_into().map_err(|_| anyhow::anyhow!("{k} must have 3 values"))
        };
        Ok(ObjectRecord {
            object_id: r.text("object_id")?.into(),
            source: r.text("source")?.into(),
            source_hash: r.text("source_hash")?.into(),
            mesh_hash: r.text("mesh_hash")?.into(),
            remesh_route: r.text("remesh_route")?.into(),
            seed: r.text("seed")?.parse().context("seed")?,
            scale_index: r.text("scale_index")?.parse().context("scale_index")?,
            scale_m: scalar("scale_m")?,
            density: scalar("density")?,
            mass_kg: scalar("mass_kg")?,
            volume_m3: scalar("volume_m3")?,
            inertia: r.tensor("inertia")?.as_f64()?.try_into().map_err(|_| anyhow::anyhow!("inertia must be 3x3"))?,
            norm_center: arr3("norm_center")?,
            norm_factor: scalar("norm_factor")?,
            com_unit: arr3("com_unit")?,
            points: rows3(&r.tensor("points")?.as_f32()?),
            normals: rows3(&r.tensor("normals")?.as_f32()?),
            region_ids: r.tensor("region_ids")?.as_u16()?,
            mesh_vertices: rows3(&r.tensor("mesh_vertices")?.as_f32()?),
            mesh_faces: rows3(&r.tensor("mesh_faces")?.as_u32()?),
            piece_vertices: rows3(&r.tensor("piece_vertices")?.as_f32()?),
            piece_faces: rows3(&r.tensor("piece_faces")?.as_u32()?),
            piece_vertex_start: r.tensor("piece_vertex_start")?.as_u32()?,
            piece_face_start: r.tensor("piece_face_start")?.as_u32()?,
            articulation: match r.meta.get("joint_kind") {
                None => None,
                Some(kind) => Some(ArticulationRecord {
                    joint_kind: kind.clone(),
                    joint_axis: arr3("joint_axis")?,
                    joint_origin: arr3("joint_origin")?,
                    joint_range: r
                        .tensor("joint_range")?
                        .as_f64()?
                        .try_into()
                        .map_err(|_| anyhow::anyhow!("joint_range must have 2 values"))?,
                    joint_inertia: scalar("joint_inertia")?,
                    part_mass_kg: scalar("part_mass_kg")?,
                    part_com: arr3("part_com")?,
                    part_inertia: r
                        .tensor("part_inertia")?
                        .as_f64()?
                        .try_into()
                        .map_err(|_| anyhow::anyhow!("part_inertia must be 3x3"))?,
                    part_ids: r.tensor("part_ids")?.as_u8()?,
                }),
            },
        })
    }
}
