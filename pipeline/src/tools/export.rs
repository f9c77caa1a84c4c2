//! `contactforge export --format manifm <shards...> <dir>`: the layouts ManiFM's public
//! loaders read (`dataset/dataset_rigidbody.py`, `dataset_mpm.py`, `dataset_deformable.py` in
//! NUS-LinS-Lab/ManiFM), so their training code can train on our data.
//!
//! Rigid: `rigid/<hand>/<object>_s<scale>.pkl`, a list of item dicts. ManiFM's item holds one
//! `f_coef` for all its palm poses, and every example here draws its own friction, so each
//! example is one item with one palm pose; the cloud fields are one shared array per file.
//! Fields: `hand` (their names: LeapHand, PandaHand, Kinova3FHand; ours otherwise),
//! `object_path`, `scale` [1], `f_coef`, `point_cloud`, `point_normal` [2048, 3] (outward:
//! their loader negates it to get the inward normal), `point_to_region_id` [2048] (int64),
//! `palm_pose` [1, 7], `joint_pos` [1, D], `contact_point_id` [1, 4] (int64, -1 = none),
//! `wrenches` [1, 1, 6] (the target wrench), `heatmap` [1, 2048, 4] (one column per contact: the
//! stored heatmap at the points nearest that contact); plus ours (`forces`, `force_map`,
//! `target_motion`, `region_mask`, `object_id`, `example_index`).
//! MPM: `mpm/<body>.pkl`, a list of one item per push: `init_state`, `target_state`,
//! `init_state_normal` [2048, 3] (outward), `action` [4, 3] (the push force in row 0),
//! `num_attached_points` (1), `attached_point_target` (the pushed cluster's point ids),
//! `heatmap` [2048, 4], `E`, `nu`; plus ours (`force_map`, `density`, `yield_stress`, `f_coef`).
//! Cloth: `cloth/<garment>_f<k>_heatmap.npz` per garment and fabric (T = 1 settled state, M
//! examples, K = N keypoints): `density`, `frictional_coeff`, `k_stiff_stretching`,
//! `k_stiff_bending`, `init_state` [T, N, 3], `init_state_normal` [T, N, 3] (estimated from
//! the cloud, up), `attached_point` [T, M, 4] (int64, 2048 = none), `attached_point_target`
//! [T, M, 2, 3], `target_state` and `all_target_state` [T, M, N, 3], `keypoints` [N],
//! `heatmap` [T, M, N, 4].
//! Left out, as none of their loaders reads them and we do not compute them: the MPM and
//! cloth `response_matrix`, `target_state_normal`, and the MPM `keypoints`.

use crate::input::python;
use anyhow::Context;
use contactforge_shards::{AnyRecord, ClothExampleRecord, MpmExampleRecord, ObjectRecord, RigidExampleRecord, ShardReader, Tensor};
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
    Int(i64),
    /// Lists of point indices (Python lists of ints).
    Lists(Vec<Vec<u32>>),
    Array(Tensor),
}

fn f32s(shape: Vec<usize>, v: impl IntoIterator<Item = f32>) -> Field {
    Field::Array(Tensor::f32(shape, v))
}

fn call(
    function: &str,
    path: &Path,
    args: impl FnOnce(Python<'_>) -> PyResult<Vec<Bound<'_, PyAny>>>,
    casts: &[(&str, &str, i64)],
) -> anyhow::Result<()> {
    py::with_helpers(|py, _| {
        static MODULE: OnceLock<Py<PyModule>> = OnceLock::new();
        let m = py::module(py, &MODULE, include_str!("export.py"), c"contactforge_export")?;
        let c = PyDict::new(py);
        for (name, dtype, none) in casts {
            c.set_item(name, (dtype, none))?;
        }
        let mut all = vec![path.to_string_lossy().into_owned().into_pyobject(py)?.into_any()];
        all.extend(args(py)?);
        all.push(c.into_any());
        m.getattr(function)?.call1(pyo3::types::PyTuple::new(py, all)?)?;
        Ok(())
    })
    .map_err(anyhow::Error::from)
}

fn dict<'py>(py: Python<'py>, fields: Vec<(&str, Field)>) -> PyResult<Bound<'py, PyAny>> {
    let d = PyDict::new(py);
    for (name, f) in fields {
        match f {
            Field::Text(s) => d.set_item(name, s)?,
            Field::Number(x) => d.set_item(name, x)?,
            Field::Int(x) => d.set_item(name, x)?,
            Field::Lists(v) => d.set_item(name, v)?,
            Field::Array(t) => d.set_item(name, (t.dtype, t.shape, py::bytes(py, &t.data)))?,
        }
    }
    Ok(d.into_any())
}

/// A pickle of `[dict(shared, **item) for item in items]`.
fn write_items(path: &Path, shared: Vec<(&str, Field)>, items: Vec<Vec<(&str, Field)>>, casts: &[(&str, &str, i64)]) -> anyhow::Result<()> {
    call(
        "write_items",
        path,
        |py| {
            let list = pyo3::types::PyList::empty(py);
            for item in items {
                list.append(dict(py, item)?)?;
            }
            Ok(vec![dict(py, shared)?, list.into_any()])
        },
        casts,
    )
}

/// ManiFM's names for the hands they trained on.
fn manifm_hand(name: &str) -> &str {
    match name {
        "leap_hand" => "LeapHand",
        "panda_gripper" => "PandaHand",
        "kinova_3f" => "Kinova3FHand",
        other => other,
    }
}

/// One heatmap column per contact (ManiFM keeps one per finger): each point's value goes to
/// the column of its nearest contact, so the maximum over columns is the stored heatmap.
fn heatmap_columns(points: &[[f32; 3]], heat: &[f32], contacts: &[u32]) -> Vec<f32> {
    let mut out = vec![0.0; points.len() * MAX_CONTACTS];
    for (i, (p, &h)) in points.iter().zip(heat).enumerate() {
        if h <= 0.0 || contacts.is_empty() {
            continue;
        }
        let d2 = |c: u32| (0..3).map(|a| (points[c as usize][a] - p[a]).powi(2)).sum::<f32>();
        let nearest = (0..contacts.len()).min_by(|&a, &b| d2(contacts[a]).total_cmp(&d2(contacts[b]))).unwrap();
        out[i * MAX_CONTACTS + nearest] = h;
    }
    out
}

fn outward(normals: &[[f32; 3]]) -> Field {
    f32s(vec![normals.len(), 3], normals.iter().flatten().map(|c| -c))
}

fn rigid_group(dir: &Path, object: &ObjectRecord, hand: &str, examples: &[RigidExampleRecord]) -> anyhow::Result<PathBuf> {
    let points = object.points.len();
    let shared = vec![
        ("hand", Field::Text(manifm_hand(hand).to_string())),
        ("object_path", Field::Text(object.source.clone())),
        ("object_id", Field::Text(object.object_id.clone())),
        ("scale", Field::Array(Tensor::f64(vec![1], [object.scale_m]))),
        ("point_cloud", f32s(vec![points, 3], object.points.iter().flatten().copied())),
        ("point_normal", outward(&object.normals)),
        ("point_to_region_id", Field::Array(Tensor::u32(vec![points], object.region_ids.iter().map(|&r| r as u32)))),
    ];
    let items = examples
        .iter()
        .map(|e| {
            let ids = (0..MAX_CONTACTS).map(|k| e.contact_ids.get(k).copied().unwrap_or(u32::MAX));
            let forces = (0..MAX_CONTACTS).flat_map(|k| e.forces.get(k).copied().unwrap_or([0.0; 3]).map(|c| c as f32));
            vec![
                ("f_coef", Field::Number(e.friction)),
                ("example_index", Field::Int(e.example_index as i64)),
                ("palm_pose", f32s(vec![1, 7], e.palm_pose.map(|c| c as f32))),
                ("joint_pos", f32s(vec![1, e.joint_pos.len()], e.joint_pos.iter().map(|&c| c as f32))),
                ("contact_point_id", Field::Array(Tensor::u32(vec![1, MAX_CONTACTS], ids))),
                ("wrenches", f32s(vec![1, 1, 6], e.target_wrench.map(|c| c as f32))),
                ("heatmap", f32s(vec![1, points, MAX_CONTACTS], heatmap_columns(&object.points, &e.heatmap, &e.contact_ids))),
                ("forces", f32s(vec![1, MAX_CONTACTS, 3], forces)),
                ("force_map", f32s(vec![1, points, 3], e.force_map.iter().flatten().copied())),
                ("target_motion", f32s(vec![1, points, 3], e.target_motion.iter().flatten().copied())),
                ("region_mask", Field::Array(Tensor::u8(vec![1, points], e.region_mask.iter().copied()))),
            ]
        })
        .collect();
    let path = dir.join("rigid").join(hand).join(format!("{}_s{}.pkl", object.object_id, object.scale_index));
    write_items(&path, shared, items, &[("contact_point_id", "int64", -1), ("point_to_region_id", "int64", -1)])?;
    Ok(path)
}

fn mpm_group(dir: &Path, body: &str, examples: &[MpmExampleRecord]) -> anyhow::Result<PathBuf> {
    let n = examples[0].points.len();
    let cloud = |v: &[[f32; 3]]| f32s(vec![v.len(), 3], v.iter().flatten().copied());
    let shared = vec![
        ("init_state_normal", outward(&examples[0].normals)),
        ("object_path", Field::Text(examples[0].source.clone())),
        ("body_id", Field::Text(body.to_string())),
    ];
    let items = examples
        .iter()
        .map(|x| {
            let pushed: Vec<u32> = (0..n as u32).filter(|&i| x.heatmap[i as usize] > 0.0).collect();
            let mut action = [[0.0f32; 3]; MAX_CONTACTS];
            action[0] = x.force.map(|c| c as f32);
            let mut heat = vec![0.0f32; n * MAX_CONTACTS];
            for (i, &h) in x.heatmap.iter().enumerate() {
                heat[i * MAX_CONTACTS] = h;
            }
            vec![
                ("init_state", cloud(&x.points)),
                ("target_state", cloud(&x.target_points)),
                ("action", f32s(vec![MAX_CONTACTS, 3], action.into_iter().flatten())),
                ("num_attached_points", Field::Int(1)),
                ("attached_point_target", Field::Lists(vec![pushed])),
                ("heatmap", f32s(vec![n, MAX_CONTACTS], heat)),
                ("E", Field::Number(x.youngs)),
                ("nu", Field::Number(x.poisson)),
                ("force_map", cloud(&x.force_map)),
                ("density", Field::Number(x.density)),
                ("yield_stress", Field::Number(x.yield_stress)),
                ("f_coef", Field::Number(x.friction)),
                ("example_index", Field::Int(x.example_index as i64)),
            ]
        })
        .collect();
    let path = dir.join("mpm").join(format!("{body}.pkl"));
    write_items(&path, shared, items, &[])?;
    Ok(path)
}

/// ManiFM's cloth loader pads contact ids with this, whatever the cloud size.
const CLOTH_PAD: i64 = 2048;

/// One garment's examples with one fabric: they share the settled cloud (T = 1).
fn cloth_group(dir: &Path, name: &str, examples: &[&ClothExampleRecord]) -> anyhow::Result<PathBuf> {
    let first = examples[0];
    let (m, n) = (examples.len(), first.points.len());
    anyhow::ensure!(examples.iter().all(|x| x.points == first.points), "{name}: examples of one fabric start from different clouds");
    anyhow::ensure!(examples.iter().all(|x| x.grasp_points.len() <= 2), "{name}: ManiFM's cloth layout holds at most 2 grasps per example");
    let ids = examples.iter().flat_map(|x| (0..MAX_CONTACTS).map(move |k| x.grasp_points.get(k).copied().unwrap_or(u32::MAX)));
    let targets = examples.iter().flat_map(|x| {
        (0..2).flat_map(move |k| match (x.grasp_points.get(k), x.grasp_motion.get(k)) {
            (Some(&g), Some(d)) => std::array::from_fn::<f32, 3, _>(|a| x.points[g as usize][a] + d[a]),
            _ => [0.0; 3],
        })
    });
    let all_targets = || f32s(vec![1, m, n, 3], examples.iter().flat_map(|x| x.target_points.iter().flatten().copied()));
    let fields = vec![
        ("density", Field::Number(first.density)),
        ("frictional_coeff", Field::Number(first.friction)),
        ("k_stiff_stretching", Field::Number(first.stretch)),
        ("k_stiff_bending", Field::Number(first.bend)),
        ("init_state", f32s(vec![1, n, 3], first.points.iter().flatten().copied())),
        ("attached_point", Field::Array(Tensor::u32(vec![1, m, MAX_CONTACTS], ids))),
        ("attached_point_target", f32s(vec![1, m, 2, 3], targets)),
        ("target_state", all_targets()),
        ("all_target_state", all_targets()),
        ("keypoints", Field::Array(Tensor::u32(vec![n], 0..n as u32))),
        (
            "heatmap",
            f32s(vec![1, m, n, MAX_CONTACTS], examples.iter().flat_map(|x| heatmap_columns(&x.points, &x.heatmap, &x.grasp_points))),
        ),
        ("example_index", Field::Array(Tensor::u32(vec![m], examples.iter().map(|x| x.example_index)))),
        ("garment_size", Field::Number(first.garment_size)),
    ];
    let path = dir.join("cloth").join(format!("{name}_heatmap.npz"));
    call(
        "write_cloth_npz",
        &path,
        |py| Ok(vec![dict(py, fields)?]),
        &[("attached_point", "int64", CLOTH_PAD), ("keypoints", "int64", -1)],
    )?;
    Ok(path)
}

pub fn export(shards: &[PathBuf], format: &str, dir: &Path) -> anyhow::Result<()> {
    match format {
        "manifm" => export_manifm(shards, dir),
        "parquet" => {
            let (written, kept, rows) = super::parquet::export_parquet(shards, dir)?;
            println!(
                "exported {rows} records of {} shards into {} ({written} Parquet files written, {kept} kept from an earlier export of the same shards)",
                shards.len(),
                dir.display()
            );
            Ok(())
        }
        _ => anyhow::bail!("unknown export format {format:?} (supported: manifm, parquet)"),
    }
}

fn export_manifm(shards: &[PathBuf], dir: &Path) -> anyhow::Result<()> {
    python::init();
    let mut counts: BTreeMap<&str, (usize, usize)> = BTreeMap::new(); // part: (files, examples)
    for shard in shards {
        let reader = ShardReader::open(shard)?;
        let mut objects: BTreeMap<(String, u32), ObjectRecord> = BTreeMap::new();
        let mut rigid: BTreeMap<(String, u32, String), Vec<RigidExampleRecord>> = BTreeMap::new();
        let mut mpm: BTreeMap<String, Vec<MpmExampleRecord>> = BTreeMap::new();
        let mut cloth: Vec<ClothExampleRecord> = Vec::new();
        for i in 0..reader.len() {
            match reader.any_record(i)? {
                AnyRecord::Object(o) => {
                    objects.insert((o.object_id.clone(), o.scale_index), o);
                }
                AnyRecord::RigidExample(e) => {
                    anyhow::ensure!(
                        e.contact_ids.len() <= MAX_CONTACTS,
                        "{}: an example with {} contacts does not fit ManiFM's {MAX_CONTACTS}",
                        shard.display(),
                        e.contact_ids.len()
                    );
                    rigid.entry((e.object_id.clone(), e.scale_index, e.hand.clone())).or_default().push(e);
                }
                AnyRecord::MpmExample(e) => {
                    mpm.entry(e.body_id.clone()).or_default().push(e);
                }
                AnyRecord::ClothExample(e) => cloth.push(e),
            }
        }
        let mut tally = |part: &'static str, examples: usize| {
            let c = counts.entry(part).or_default();
            c.0 += 1;
            c.1 += examples;
        };
        for ((object_id, scale, hand), examples) in &rigid {
            let object = objects
                .get(&(object_id.clone(), *scale))
                .with_context(|| format!("{}: examples of {object_id} without its object record", shard.display()))?;
            rigid_group(dir, object, hand, examples)?;
            tally("rigid", examples.len());
        }
        for (body, examples) in &mpm {
            mpm_group(dir, body, examples)?;
            tally("mpm", examples.len());
        }
        // One file per garment and fabric, fabrics numbered in the order they appear.
        let mut fabrics: Vec<(String, [u64; 4], Vec<&ClothExampleRecord>)> = Vec::new();
        for x in &cloth {
            let fabric = [x.density, x.stretch, x.bend, x.friction].map(f64::to_bits);
            match fabrics.iter_mut().find(|(g, f, _)| *g == x.garment_id && *f == fabric) {
                Some((_, _, v)) => v.push(x),
                None => fabrics.push((x.garment_id.clone(), fabric, vec![x])),
            }
        }
        let mut per_garment: BTreeMap<String, usize> = BTreeMap::new();
        for (garment, _, examples) in &fabrics {
            let k = per_garment.entry(garment.clone()).or_default();
            cloth_group(dir, &format!("{garment}_f{k}"), examples).with_context(|| format!("{}", shard.display()))?;
            *k += 1;
            tally("cloth", examples.len());
        }
    }
    let parts: Vec<String> = counts
        .iter()
        .map(|(part, (files, examples))| format!("{examples} {part} examples in {files} files under {}/{part}", dir.display()))
        .collect();
    println!("exported {}", if parts.is_empty() { "nothing (the shards hold no examples)".into() } else { parts.join(", ") });
    Ok(())
}
