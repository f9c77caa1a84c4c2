//! Rigid example records (one labelled grasp of one object at one scale by one hand) and hand
//! records (one per hand, stored as a shard attachment). See SCHEMA.md for every field.

use crate::tensors::{rows, Record, Tensor};
use anyhow::Context;

#[derive(Clone, Debug, PartialEq)]
pub struct ExampleRecord {
    pub object_id: String,
    pub scale_index: u32,
    pub hand: String,
    pub example_index: u32,
    pub seed: u64,
    pub palm_pose: [f64; 7],
    pub joint_pos: Vec<f64>,
    pub contact_ids: Vec<u32>,
    pub fingertip_ids: Vec<u32>,
    pub contact_points: Vec<[f64; 3]>,
    pub contact_normals: Vec<[f64; 3]>,
    pub fingertip_points: Vec<[f64; 3]>,
    pub forces: Vec<[f64; 3]>,
    pub friction: f64,
    pub wrench: [f64; 6],
    pub target_wrench: [f64; 6],
    pub dt: f64,
    pub translation: [f64; 3],
    pub rotation: [f64; 3],
    pub target_motion: Vec<[f32; 3]>,
    pub heatmap: Vec<f32>,
    pub force_map: Vec<[f32; 3]>,
    pub region_mask: Vec<u8>,
    pub hand_points: Vec<[f32; 3]>,
    pub penetration: f64,
    /// Articulated objects: P^J [6], the generalized force P^J . wrench, and the joint
    /// displacement over dt.
    pub joint: Option<([f64; 6], f64, f64)>,
    /// Force-closure certificate forces [K, 3], when the contacts are force closure.
    pub closure_forces: Option<Vec<[f64; 3]>>,
}

fn fixed<const N: usize>(v: Vec<f64>, name: &str) -> anyhow::Result<[f64; N]> {
    v.try_into().map_err(|_| anyhow::anyhow!("{name} must have {N} values"))
}

impl ExampleRecord {
    pub fn to_record(&self) -> Record {
        let mut r = Record::with_meta([
            ("kind", "rigid_example".to_string()),
            ("object_id", self.object_id.clone()),
            ("scale_index", self.scale_index.to_string()),
            ("hand", self.hand.clone()),
            ("example_index", self.example_index.to_string()),
            ("seed", self.seed.to_string()),
        ]);
        let k = self.contact_ids.len();
        let n = self.heatmap.len();
        r.put("palm_pose", Tensor::f64(vec![7], self.palm_pose));
        r.put("joint_pos", Tensor::f64(vec![self.joint_pos.len()], self.joint_pos.iter().copied()));
        r.put("contact_ids", Tensor::u32(vec![k], self.contact_ids.iter().copied()));
        r.put("fingertip_ids", Tensor::u32(vec![k], self.fingertip_ids.iter().copied()));
        r.put_rows_f64("contact_points", &self.contact_points);
        r.put_rows_f64("contact_normals", &self.contact_normals);
        r.put_rows_f64("fingertip_points", &self.fingertip_points);
        r.put_rows_f64("forces", &self.forces);
        r.put_f64("friction", self.friction);
        r.put("wrench", Tensor::f64(vec![6], self.wrench));
        r.put("target_wrench", Tensor::f64(vec![6], self.target_wrench));
        r.put_f64("dt", self.dt);
        r.put("translation", Tensor::f64(vec![3], self.translation));
        r.put("rotation", Tensor::f64(vec![3], self.rotation));
        r.put_rows("target_motion", &self.target_motion);
        r.put("heatmap", Tensor::f32(vec![n], self.heatmap.iter().copied()));
        r.put_rows("force_map", &self.force_map);
        r.put("region_mask", Tensor::u8(vec![n], self.region_mask.iter().copied()));
        r.put_rows("hand_points", &self.hand_points);
        r.put_f64("penetration", self.penetration);
        r.put_flag("force_closure", self.closure_forces.is_some());
        r.put_rows_f64("closure_forces", self.closure_forces.as_deref().unwrap_or(&vec![[0.0; 3]; k]));
        if let Some((projection, effort, displacement)) = &self.joint {
            r.put("joint_projection", Tensor::f64(vec![6], *projection));
            r.put_f64("joint_effort", *effort);
            r.put_f64("joint_displacement", *displacement);
        }
        r
    }

    pub fn from_record(r: &Record) -> anyhow::Result<ExampleRecord> {
        let f64s = |k: &str| r.tensor(k)?.as_f64();
        let scalar = |k: &str| -> anyhow::Result<f64> { f64s(k)?.first().copied().with_context(|| format!("{k} is empty")) };
        Ok(ExampleRecord {
            object_id: r.text("object_id")?.into(),
            scale_index: r.text("scale_index")?.parse().context("scale_index")?,
            hand: r.text("hand")?.into(),
            example_index: r.text("example_index")?.parse().context("example_index")?,
            seed: r.text("seed")?.parse().context("seed")?,
            palm_pose: fixed(f64s("palm_pose")?, "palm_pose")?,
            joint_pos: f64s("joint_pos")?,
            contact_ids: r.tensor("contact_ids")?.as_u32()?,
            fingertip_ids: r.tensor("fingertip_ids")?.as_u32()?,
            contact_points: rows(&f64s("contact_points")?),
            contact_normals: rows(&f64s("contact_normals")?),
            fingertip_points: rows(&f64s("fingertip_points")?),
            forces: rows(&f64s("forces")?),
            friction: scalar("friction")?,
            wrench: fixed(f64s("wrench")?, "wrench")?,
            target_wrench: fixed(f64s("target_wrench")?, "target_wrench")?,
            dt: scalar("dt")?,
            translation: fixed(f64s("translation")?, "translation")?,
            rotation: fixed(f64s("rotation")?, "rotation")?,
            target_motion: rows(&r.tensor("target_motion")?.as_f32()?),
            heatmap: r.tensor("heatmap")?.as_f32()?,
            force_map: rows(&r.tensor("force_map")?.as_f32()?),
            region_mask: r.tensor("region_mask")?.as_u8()?,
            hand_points: rows(&r.tensor("hand_points")?.as_f32()?),
            penetration: scalar("penetration")?,
            closure_forces: if r.tensor("force_closure")?.as_u8()?.first() == Some(&1) {
                Some(rows(&f64s("closure_forces")?))
            } else {
                None
            },
            joint: if r.tensors.contains_key("joint_projection") {
                Some((fixed(f64s("joint_projection")?, "joint_projection")?, scalar("joint_effort")?, scalar("joint_displacement")?))
            } else {
                None
            },
        })
    }
}

/// A hand as the data needs it, and everything needed to re-check a label without the config
/// files: the config's and the URDF's text and every mesh file the URDF names (so the hand
/// rebuilds bit for bit), fingertips, the allowed-collision matrix and the rest-pose cloud
/// (palm frame, normals out of the hand).
#[derive(Clone, Debug, PartialEq)]
pub struct HandRecord {
    pub name: String,
    pub urdf: String,
    pub content_hash: String,
    pub palm_link: String,
    pub joint_names: Vec<String>,
    pub fingertip_links: Vec<String>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub rest: Vec<f64>,
    pub fingertip_radius: Vec<f64>,
    /// Contact sphere centres in their fingertip link's frame.
    pub fingertip_offsets: Vec<[f64; 3]>,
    /// Pad pushing directions (link frame); zero for round fingertips.
    pub pad_normals: Vec<[f64; 3]>,
    /// Link pairs never checked for self-collision, with the reason (`adjacent`, `at_rest`,
    /// `always`, `never`).
    pub allowed_collisions: Vec<(String, String, String)>,
    pub config_text: String,
    pub urdf_text: String,
    /// Mesh files by the filename the URDF writes, with their bytes.
    pub mesh_files: Vec<(String, Vec<u8>)>,
    pub points: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
}

/// Tensor-name prefix of the mesh files a hand record carries.
const MESH_FILE: &str = "mesh_file:";

impl HandRecord {
    pub fn to_record(&self) -> Record {
        let matrix: Vec<String> = self.allowed_collisions.iter().map(|(a, b, why)| format!("{a} {b} {why}")).collect();
        let mut r = Record::with_meta([
            ("kind", "hand".to_string()),
            ("name", self.name.clone()),
            ("urdf", self.urdf.clone()),
            ("content_hash", self.content_hash.clone()),
            ("palm_link", self.palm_link.clone()),
            ("joint_names", self.joint_names.join(",")),
            ("fingertip_links", self.fingertip_links.join(",")),
            ("allowed_collisions", matrix.join(";")),
            ("config_text", self.config_text.clone()),
            ("urdf_text", self.urdf_text.clone()),
        ]);
        for (name, v) in
            [("lower", &self.lower), ("upper", &self.upper), ("rest", &self.rest), ("fingertip_radius", &self.fingertip_radius)]
        {
            r.put(name, Tensor::f64(vec![v.len()], v.iter().copied()));
        }
        r.put_rows_f64("fingertip_offsets", &self.fingertip_offsets);
        r.put_rows_f64("pad_normals", &self.pad_normals);
        for (file, bytes) in &self.mesh_files {
            r.put(&format!("{MESH_FILE}{file}"), Tensor::u8(vec![bytes.len()], bytes.iter().copied()));
        }
        r.put_rows("points", &self.points);
        r.put_rows("normals", &self.normals);
        r
    }

    pub fn from_record(r: &Record) -> anyhow::Result<HandRecord> {
        let list = |key: &str| -> anyhow::Result<Vec<String>> {
            Ok(r.text(key)?.split(',').filter(|s| !s.is_empty()).map(str::to_string).collect())
        };
        let f64s = |name: &str| -> anyhow::Result<Vec<f64>> { r.tensor(name)?.as_f64() };
        let allowed_collisions = r
            .text("allowed_collisions")?
            .split(';')
            .filter(|s| !s.is_empty())
            .map(|entry| {
                let parts: Vec<&str> = entry.split(' ').collect();
                anyhow::ensure!(parts.len() == 3, "allowed_collisions entry {entry:?} is not `link link reason`");
                Ok((parts[0].to_string(), parts[1].to_string(), parts[2].to_string()))
            })
            .collect::<anyhow::Result<_>>()?;
        let mesh_files = r
            .tensors
            .iter()
            .filter_map(|(name, t)| name.strip_prefix(MESH_FILE).map(|file| Ok((file.to_string(), t.as_u8()?))))
            .collect::<anyhow::Result<_>>()?;
        Ok(HandRecord {
            name: r.text("name")?.into(),
            urdf: r.text("urdf")?.into(),
            content_hash: r.text("content_hash")?.into(),
            palm_link: r.text("palm_link")?.into(),
            joint_names: list("joint_names")?,
            fingertip_links: list("fingertip_links")?,
            lower: f64s("lower")?,
            upper: f64s("upper")?,
            rest: f64s("rest")?,
            fingertip_radius: f64s("fingertip_radius")?,
            fingertip_offsets: rows(&f64s("fingertip_offsets")?),
            pad_normals: rows(&f64s("pad_normals")?),
            allowed_collisions,
            config_text: r.text("config_text")?.into(),
            urdf_text: r.text("urdf_text")?.into(),
            mesh_files,
            points: rows(&r.tensor("points")?.as_f32()?),
            normals: rows(&r.tensor("normals")?.as_f32()?),
        })
    }
}
