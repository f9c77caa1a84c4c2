//! 3D deformable example records (one push of one MLS-MPM body). See SCHEMA.md for every field.

use crate::tensors::{rows, Record, Tensor};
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
        let mut r = Record::default();
        for (k, v) in [
            ("kind", "mpm_example".to_string()),
            ("body_id", self.body_id.clone()),
            ("source", self.source.clone()),
            ("example_index", self.example_index.to_string()),
            ("seed", self.seed.to_string()),
            ("settle_steps", self.settle_steps.to_string()),
            ("steps", self.steps.to_string()),
        ] {
            r.meta.insert(k.into(), v);
        }
        let n = self.points.len();
        let flat = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<_>>();
        let motion: Vec<f32> = self.points.iter().zip(&self.target_points).flat_map(|(a, b)| [b[0] - a[0], b[1] - a[1], b[2] - a[2]]).collect();
        let t = &mut r.tensors;
        let mut put = |name: &str, v: Tensor| {
            t.insert(name.into(), v);
        };
        let scalar = |v: f64| Tensor::f64(vec![], [v]);
        put("points", Tensor::f32(vec![n, 3], flat(&self.points)));
        put("normals", Tensor::f32(vec![n, 3], flat(&self.normals)));
        put("cluster_ids", Tensor::u16(vec![n], self.cluster_ids.iter().copied()));
        put("target_points", Tensor::f32(vec![n, 3], flat(&self.target_points)));
        put("target_motion", Tensor::f32(vec![n, 3], motion));
        put("heatmap", Tensor::f32(vec![n], self.heatmap.iter().copied()));
        put("force_map", Tensor::f32(vec![n, 3], flat(&self.force_map)));
        put("pushed_cluster", Tensor::u32(vec![], [self.pushed_cluster]));
        put("force", Tensor::f64(vec![3], self.force));
        put("push_duration", scalar(self.push_duration));
        put("pushed_particles", Tensor::u32(vec![], [self.pushed_particles]));
        put("youngs", scalar(self.youngs));
        put("poisson", scalar(self.poisson));
        put("density", scalar(self.density));
        put("yield_stress", scalar(self.yield_stress));
        put("friction", scalar(self.friction));
        put("dt", scalar(self.dt));
        put("duration", scalar(self.duration));
        put("at_rest", Tensor::u8(vec![], [u8::from(self.at_rest)]));
        put("particles", Tensor::u32(vec![], [self.particles]));
        put("particle_volume", scalar(self.particle_volume));
        put("grid", Tensor::u32(vec![], [self.grid]));
        put("ground", scalar(self.ground));
        put("damping", scalar(self.damping));
        put("gravity", Tensor::f64(vec![3], self.gravity));
        put("body_scale", scalar(self.body_scale));
        put("body_offset", Tensor::f64(vec![3], self.body_offset));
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
