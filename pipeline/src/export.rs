//! `contactforge export --format manifm <shards...> --out <dir>`: ManiFM's own on-disk layout
//! (DESIGN.md §1), so their public training code can read our data.
//!
//! Rigid: one pickle per (object, scale, hand), `rigid/<hand>/<object>_s<scale>.pkl`, with their
//! field names: `point_cloud`, `point_normal` [2048, 3], `point_to_region_id` [2048],
//! `palm_pose` [N, 7], `joint_pos` [N, D], `contact_point_id` [N, 4] (-1 = none), `wrenches`
//! [N, 6] (target wrenches), `heatmap` [N, 2048], `f_coef` [N], `scale`, `hand`, `object_path`;
//! plus ours under the shard names (`forces`, `force_map`, `target_motion`, `region_mask`).
//! Deformable (MLS-MPM): one pickle per body, `mpm/<body>.pkl`, the same naming style (ManiFM's
//! own MPM layout is not public): `point_cloud`, `target_point_cloud`, `motion` [E, 2048, 3],
//! `point_normal` [2048, 3], `heatmap` [E, 2048], `force_map` [E, 2048, 3], and per example
//! `youngs_modulus`, `poisson_ratio`, `density`, `yield_stress`, `f_coef` [E].

use crate::python;
use anyhow::Context;
use contactforge_shards::{ExampleRecord, MpmExampleRecord, ObjectRecord, Record, ShardReader, Tensor};
use contactforge_stages::py;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Most contacts a ManiFM example has (their `contact_point_id` is [N, 4]).
const MAX_CONTACTS: usize = 4;

enum Field {
    Text(String),
    Number(f64),
    Array(Tensor),
}

fn f32s(shape: Vec<usize>, v: impl IntoIterator<Item = f32>) -> Field {
    Field::Array(Tensor::f32(shape, v))
}

fn write_pickle(path: &Path, fields: Vec<(&str, Field)>, casts: &[(&str, &str)]) -> anyhow::Result<()> {
    py::with_helpers(|py, _| {
        static MODULE: OnceLock<Py<PyModule>> = OnceLock::new();
        let m = py::module(py, &MODULE, include_str!("py/export.py"), c"contactforge_export")?;
        let d = PyDict::new(py);
        for (name, f) in fields {
            match f {
                Field::Text(s) => d.set_item(name, s)?,
                Field::Number(x) => d.set_item(name, x)?,
                Field::Array(t) => d.set_item(name, (t.dtype, t.shape, py::bytes(py, &t.data)))?,
            }
        }
        let c = PyDict::new(py);
        for (name, dtype) in casts {
            c.set_item(name, dtype)?;
        }
        m.getattr("write")?.call1((path.to_string_lossy().into_owned(), d, c))?;
        Ok(())
    })
}

fn rigid_group(dir: &Path, object: &ObjectRecord, hand: &str, examples: &[ExampleRecord]) -> anyhow::Result<PathBuf> {
    let n = examples.len();
    let points = object.points.len();
    let d = examples[0].joint_pos.len();
    let ids: Vec<u32> = examples
        .iter()
        .flat_map(|e| (0..MAX_CONTACTS).map(move |k| e.contact_ids.get(k).copied().unwrap_or(u32::MAX)))
        .collect();
    let forces: Vec<f32> = examples.iter().flat_map(|e| (0..MAX_CONTACTS).flat_map(move |k| e.forces.get(k).copied().unwrap_or([0.0; 3]).map(|c| c as f32))).collect();
    let fields = vec![
        ("point_cloud", f32s(vec![points, 3], object.points.iter().flatten().copied())),
        ("point_normal", f32s(vec![points, 3], object.normals.iter().flatten().copied())),
        ("point_to_region_id", Field::Array(Tensor::u32(vec![points], object.region_ids.iter().map(|&r| r as u32)))),
        ("palm_pose", f32s(vec![n, 7], examples.iter().flat_map(|e| e.palm_pose.map(|c| c as f32)))),
        ("joint_pos", f32s(vec![n, d], examples.iter().flat_map(|e| e.joint_pos.iter().map(|&c| c as f32)))),
        ("contact_point_id", Field::Array(Tensor::u32(vec![n, MAX_CONTACTS], ids))),
        ("wrenches", f32s(vec![n, 6], examples.iter().flat_map(|e| e.target_wrench.map(|c| c as f32)))),
        ("heatmap", f32s(vec![n, points], examples.iter().flat_map(|e| e.heatmap.iter().copied()))),
        ("f_coef", f32s(vec![n], examples.iter().map(|e| e.friction as f32))),
        ("forces", f32s(vec![n, MAX_CONTACTS, 3], forces)),
        ("force_map", f32s(vec![n, points, 3], examples.iter().flat_map(|e| e.force_map.iter().flatten().copied()))),
        ("target_motion", f32s(vec![n, points, 3], examples.iter().flat_map(|e| e.target_motion.iter().flatten().copied()))),
        ("region_mask", Field::Array(Tensor::u8(vec![n, points], examples.iter().flat_map(|e| e.region_mask.iter().copied())))),
        ("scale", Field::Number(object.scale_m)),
        ("hand", Field::Text(hand.to_string())),
        ("object_path", Field::Text(object.source.clone())),
        ("object_id", Field::Text(object.object_id.clone())),
    ];
    let path = dir.join("rigid").join(hand).join(format!("{}_s{}.pkl", object.object_id, object.scale_index));
    // u32::MAX stands for "no contact"; as int64 it becomes -1 (ManiFM's marker).
    write_pickle(&path, fields, &[("contact_point_id", "int64"), ("point_to_region_id", "int64")])?;
    Ok(path)
}

fn mpm_group(dir: &Path, body: &str, examples: &[MpmExampleRecord]) -> anyhow::Result<PathBuf> {
    let e = examples.len();
    let n = examples[0].points.len();
    let each = |f: fn(&MpmExampleRecord) -> f64| f32s(vec![e], examples.iter().map(move |x| f(x) as f32));
    let clouds = |f: fn(&MpmExampleRecord) -> &Vec<[f32; 3]>| f32s(vec![e, n, 3], examples.iter().flat_map(move |x| f(x).iter().flatten().copied()));
    let fields = vec![
        ("point_cloud", clouds(|x| &x.points)),
        ("target_point_cloud", clouds(|x| &x.target_points)),
        ("motion", f32s(vec![e, n, 3], examples.iter().flat_map(|x| x.points.iter().zip(&x.target_points).flat_map(|(a, b)| [b[0] - a[0], b[1] - a[1], b[2] - a[2]])))),
        ("point_normal", f32s(vec![n, 3], examples[0].normals.iter().flatten().copied())),
        ("heatmap", f32s(vec![e, n], examples.iter().flat_map(|x| x.heatmap.iter().copied()))),
        ("force_map", clouds(|x| &x.force_map)),
        ("youngs_modulus", each(|x| x.youngs)),
        ("poisson_ratio", each(|x| x.poisson)),
        ("density", each(|x| x.density)),
        ("yield_stress", each(|x| x.yield_stress)),
        ("f_coef", each(|x| x.friction)),
        ("object_path", Field::Text(examples[0].source.clone())),
    ];
    let path = dir.join("mpm").join(format!("{body}.pkl"));
    write_pickle(&path, fields, &[])?;
    Ok(path)
}

pub fn export(shards: &[PathBuf], format: &str, dir: &Path) -> anyhow::Result<()> {
    anyhow::ensure!(format == "manifm", "unknown export format {format:?} (supported: manifm)");
    python::init();
    let (mut rigid_files, mut rigid_examples, mut mpm_files, mut mpm_examples) = (0, 0, 0, 0);
    for shard in shards {
        let reader = ShardReader::open(shard)?;
        let mut objects: BTreeMap<(String, u32), ObjectRecord> = BTreeMap::new();
        let mut rigid: BTreeMap<(String, u32, String), Vec<ExampleRecord>> = BTreeMap::new();
        let mut mpm: BTreeMap<String, Vec<MpmExampleRecord>> = BTreeMap::new();
        for i in 0..reader.len() {
            let record: Record = reader.record(i)?;
            match reader.kind(i) {
                Some("object") => {
                    let o = ObjectRecord::from_record(&record)?;
                    objects.insert((o.object_id.clone(), o.scale_index), o);
                }
                Some("rigid_example") => {
                    let e = ExampleRecord::from_record(&record)?;
                    anyhow::ensure!(e.contact_ids.len() <= MAX_CONTACTS, "{}: an example with {} contacts does not fit ManiFM's {MAX_CONTACTS}", shard.display(), e.contact_ids.len());
                    rigid.entry((e.object_id.clone(), e.scale_index, e.hand.clone())).or_default().push(e);
                }
                Some("mpm_example") => {
                    let e = MpmExampleRecord::from_record(&record)?;
                    mpm.entry(e.body_id.clone()).or_default().push(e);
                }
                _ => {}
            }
        }
        for ((object_id, scale, hand), examples) in &rigid {
            let object = objects.get(&(object_id.clone(), *scale)).with_context(|| format!("{}: examples of {object_id} without its object record", shard.display()))?;
            rigid_group(dir, object, hand, examples)?;
            rigid_files += 1;
            rigid_examples += examples.len();
        }
        for (body, examples) in &mpm {
            mpm_group(dir, body, examples)?;
            mpm_files += 1;
            mpm_examples += examples.len();
        }
    }
    println!("exported {rigid_examples} rigid examples in {rigid_files} pickles under {}/rigid and {mpm_examples} deformable examples in {mpm_files} pickles under {}/mpm", dir.display(), dir.display());
    Ok(())
}
