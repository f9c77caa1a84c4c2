//! 3D deformable example records (one push of one MLS-MPM body). See SCHEMA.md for every field.

use crate::tensors::{displacements, rows, Record, Tensor};
use anyhow::Context;

#[derive(Clone, Debug, PartialEq)]
pub struct MpmExampleRecord {
    /// `mpm-<object id>` for recipe objects, `rope-<i>` for procedural ropes.
    pub body_id: String,
    pub source: String,
    pub example_index: u32,
    pub seed: u64,
    /// Tracked surface cloud after settling on the ground, in the simulation domain (unit cube).
    pub points: Vec<[f32; 3]>,
    /// Inward normals of the cloud at rest (before settling).
    pub normals: Vec<[f32; 3]>,
    pub cluster_ids: Vec<u16>,
    pub target_points: Vec<[f32; 3]>,
    pub heatmap: Vec<f32>,
    pub force_map: Vec<[f32; 3]>,
    pub pushed_cluster: u32,
    pub force: [f64; 3],
    pub push_duration: f64,
    pub pushed_particles: u32,
    pub youngs: f64,
    pub poisson: f64,
    pub density: f64,
    /// 0 for elastic bodies.
    pub yield_stress: f64,
    pub friction: f64,
    pub dt: f64,
    pub settle_steps: u64,
    pub steps: u64,
    pub duration: f64,
    pub at_rest: bool,
    pub particles: u32,
    pub particle_volume: f64,
    pub grid: u32,
    pub ground: f64,
    pub damping: f64,
    pub gravity: [f64; 3],
    /// Body frame -> domain: x = scale * x_body + offset.
    pub body_scale: f64,
    pub body_offset: [f64; 3],
}

impl MpmExampleRecord {
    pub fn to_record(&self) -> Record {
        let mut r = Record::with_meta([
            ("kind", "mpm_example".to_string()),
            ("body_id", self.body_id.clone()),
            ("source", self.source.clone()),
            ("example_index", self.example_index.to_string()),
            ("seed", self.seed.to_string()),
            ("settle_steps", self.settle_steps.to_string()),
            ("steps", self.steps.to_string()),
        ]);
        let n = self.points.len();
        r.put_rows("points", &self.points);
        r.put_rows("normals", &self.normals);
        r.put("cluster_ids", Tensor::u16(vec![n], self.cluster_ids.iter().copied()));
        r.put_rows("target_points", &self.target_points);
        r.put("target_motion", Tensor::f32(vec![n, 3], displacements(&self.points, &self.target_points)));
        r.put("heatmap", Tensor::f32(vec![n], self.heatmap.iter().copied()));
        r.put_rows("force_map", &self.force_map);
        r.put_u32("pushed_cluster", self.pushed_cluster);
        r.put_u32("pushed_particles", self.pushed_particles);
        r.put_u32("particles", self.particles);
        r.put_u32("grid", self.grid);
        for (name, v) in [
            ("push_duration", self.push_duration),
            ("youngs", self.youngs),
            ("poisson", self.poisson),
            ("density", self.density),
            ("yield_stress", self.yield_stress),
            ("friction", self.friction),
            ("dt", self.dt),
            ("duration", self.duration),
            ("particle_volume", self.particle_volume),
            ("ground", self.ground),
            ("damping", self.damping),
            ("body_scale", self.body_scale),
        ] {
            r.put_f64(name, v);
        }
        r.put_flag("at_rest", self.at_rest);
        for (name, v) in [("force", self.force), ("gravity", self.gravity), ("body_offset", self.body_offset)] {
            r.put(name, Tensor::f64(vec![3], v));
        }
        r
    }

    pub fn from_record(r: &Record) -> anyhow::Result<MpmExampleRecord> {
        let f32s = |k: &str| r.tensor(k)?.as_f32();
        let scalar = |k: &str| r.f64_scalar(k);
        let u32_scalar = |k: &str| r.u32_scalar(k);
        let three = |k: &str| r.f64_array::<3>(k);
        Ok(MpmExampleRecord {
            body_id: r.text("body_id")?.into(),
            source: r.text("source")?.into(),
            example_index: r.text("example_index")?.parse().context("example_index")?,
            seed: r.text("seed")?.parse().context("seed")?,
            settle_steps: r.text("settle_steps")?.parse().context("settle_steps")?,
            steps: r.text("steps")?.parse().context("steps")?,
            points: rows(&f32s("points")?),
            normals: rows(&f32s("normals")?),
            cluster_ids: r.tensor("cluster_ids")?.as_u16()?,
            target_points: rows(&f32s("target_points")?),
            heatmap: f32s("heatmap")?,
            force_map: rows(&f32s("force_map")?),
            pushed_cluster: u32_scalar("pushed_cluster")?,
            force: three("force")?,
            push_duration: scalar("push_duration")?,
            pushed_particles: u32_scalar("pushed_particles")?,
            youngs: scalar("youngs")?,
            poisson: scalar("poisson")?,
            density: scalar("density")?,
            yield_stress: scalar("yield_stress")?,
            friction: scalar("friction")?,
            dt: scalar("dt")?,
            duration: scalar("duration")?,
            at_rest: r.flag("at_rest")?,
            particles: u32_scalar("particles")?,
            particle_volume: scalar("particle_volume")?,
            grid: u32_scalar("grid")?,
            ground: scalar("ground")?,
            damping: scalar("damping")?,
            gravity: three("gravity")?,
            body_scale: scalar("body_scale")?,
            body_offset: three("body_offset")?,
        })
    }
}
