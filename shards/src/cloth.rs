//! Cloth example records (one drag or fold of one garment). See SCHEMA.md for every field.

use crate::tensors::{displacements, rows, Record, Tensor};
use anyhow::Context;

#[derive(Clone, Debug, PartialEq)]
pub struct ClothExampleRecord {
    /// `cloth-<name>` for garment files, `cloth-<outline>-<i>` for procedural outlines.
    pub garment_id: String,
    pub source: String,
    pub example_index: u32,
    pub seed: u64,
    /// `drag` or `fold`.
    pub motion: String,
    /// Tracked surface cloud on the garment lying flat, in DiffCloth length units (du).
    pub points: Vec<[f32; 3]>,
    pub target_points: Vec<[f32; 3]>,
    /// Contact heatmap: 1 at the grasp points, Gaussian falloff.
    pub heatmap: Vec<f32>,
    /// Per point: the motion of its nearest grasp, scaled by the heatmap.
    pub motion_map: Vec<[f32; 3]>,
    /// Cloud points nearest the grasped vertices, the vertices, and each grasp's motion (du).
    pub grasp_points: Vec<u32>,
    pub grasp_vertices: Vec<u32>,
    pub grasp_motion: Vec<[f32; 3]>,
    pub density: f64,
    pub stretch: f64,
    pub bend: f64,
    pub friction: f64,
    pub dt: f64,
    pub thickness: f64,
    pub steps: u64,
    pub duration: f64,
    pub at_rest: bool,
    pub vertices: u32,
    pub triangles: u32,
    /// Longest side of the garment lying flat (du); `2 / garment_size` scales a cloud into the
    /// 2-unit cube of the paper's cloth metrics.
    pub garment_size: f64,
    pub gravity: [f64; 3],
}

impl ClothExampleRecord {
    pub fn to_record(&self) -> Record {
        let mut r = Record::with_meta([
            ("kind", "cloth_example".to_string()),
            ("garment_id", self.garment_id.clone()),
            ("source", self.source.clone()),
            ("example_index", self.example_index.to_string()),
            ("seed", self.seed.to_string()),
            ("motion", self.motion.clone()),
            ("steps", self.steps.to_string()),
            ("length_unit", "du".to_string()),
        ]);
        let (n, k) = (self.points.len(), self.grasp_points.len());
        r.put_rows("points", &self.points);
        r.put_rows("target_points", &self.target_points);
        r.put("target_motion", Tensor::f32(vec![n, 3], displacements(&self.points, &self.target_points)));
        r.put("heatmap", Tensor::f32(vec![n], self.heatmap.iter().copied()));
        r.put_rows("motion_map", &self.motion_map);
        r.put("grasp_points", Tensor::u32(vec![k], self.grasp_points.iter().copied()));
        r.put("grasp_vertices", Tensor::u32(vec![k], self.grasp_vertices.iter().copied()));
        r.put_rows("grasp_motion", &self.grasp_motion);
        for (name, v) in [
            ("density", self.density),
            ("stretch", self.stretch),
            ("bend", self.bend),
            ("friction", self.friction),
            ("dt", self.dt),
            ("thickness", self.thickness),
            ("duration", self.duration),
            ("garment_size", self.garment_size),
        ] {
            r.put_f64(name, v);
        }
        r.put_flag("at_rest", self.at_rest);
        r.put_u32("vertices", self.vertices);
        r.put_u32("triangles", self.triangles);
        r.put("gravity", Tensor::f64(vec![3], self.gravity));
        r
    }

    pub fn from_record(r: &Record) -> anyhow::Result<ClothExampleRecord> {
        let f32s = |k: &str| r.tensor(k)?.as_f32();
        let scalar = |k: &str| r.f64_scalar(k);
        let u32_scalar = |k: &str| r.u32_scalar(k);
        Ok(ClothExampleRecord {
            garment_id: r.text("garment_id")?.into(),
            source: r.text("source")?.into(),
            example_index: r.text("example_index")?.parse().context("example_index")?,
            seed: r.text("seed")?.parse().context("seed")?,
            motion: r.text("motion")?.into(),
            steps: r.text("steps")?.parse().context("steps")?,
            points: rows(&f32s("points")?),
            target_points: rows(&f32s("target_points")?),
            heatmap: f32s("heatmap")?,
            motion_map: rows(&f32s("motion_map")?),
            grasp_points: r.tensor("grasp_points")?.as_u32()?,
            grasp_vertices: r.tensor("grasp_vertices")?.as_u32()?,
            grasp_motion: rows(&f32s("grasp_motion")?),
            density: scalar("density")?,
            stretch: scalar("stretch")?,
            bend: scalar("bend")?,
            friction: scalar("friction")?,
            dt: scalar("dt")?,
            thickness: scalar("thickness")?,
            duration: scalar("duration")?,
            at_rest: r.flag("at_rest")?,
            vertices: u32_scalar("vertices")?,
            triangles: u32_scalar("triangles")?,
            garment_size: scalar("garment_size")?,
            gravity: r.f64_array("gravity")?,
        })
    }
}
