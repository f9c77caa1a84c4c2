//! The label stage of one object: for every scale and every hand, generate rigid grasp labels
//! (stages::rigid) and cache them per hand, so adding a hand or changing its config redoes only
//! that hand. Also turns cached grasps into shard records.

use crate::input::hands::LoadedHand;
use crate::input::recipe::{Recipe, Rigid};
use crate::rundir::cache::{key, Cache};
use contactforge_shards::{HandRecord, RigidExampleRecord};
use contactforge_stages::object::{label_scene, Cloud, ObjectSeeds, Prepared};
use contactforge_stages::rigid::scene::knn_graph;
use contactforge_stages::rigid::{dense, generate_within, grid_cell, CloudView, Grasp, HandContext, LabelParams, Stats};
use contactforge_stages::seed;
use nalgebra::Point3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Hands loaded once per run, with their reachable-configuration samples.
pub struct Labeler<'h> {
    pub hands: &'h [LoadedHand],
    pub contexts: Vec<HandContext<'h>>,
    pub params: LabelParams,
}

impl<'h> Labeler<'h> {
    pub fn new(hands: &'h [LoadedHand], labels: &Rigid) -> Labeler<'h> {
        let contexts = hands.iter().map(|h| HandContext::new(&h.model, &labels.params)).collect();
        Labeler { hands, contexts, params: labels.params.clone() }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScaleLabels {
    pub grasps: Vec<Grasp>,
    pub stats: Stats,
}

/// Where one hand's labels for an object sit in the cache.
#[derive(Clone, Debug)]
pub struct HandLabelKey {
    pub hand: usize,
    pub key: String,
    pub stats: Stats,
}

/// Run (or reuse) the labels of every hand for one object, within `objects.timeout_s`. Returns
/// the per-hand keys and whether everything came from the cache.
pub fn label_object(
    labeler: &Labeler,
    recipe: &Recipe,
    scales: &[f64],
    seeds: &ObjectSeeds,
    prepared: &Prepared,
    cloud_key: &str,
    cloud: impl Fn() -> anyhow::Result<Cloud>,
    cache: &Cache,
) -> anyhow::Result<(Vec<HandLabelKey>, bool)> {
    // One time limit for the stage, over every hand and size.
    let deadline = crate::kinds::objects::stage_deadline(recipe);
    let mut out = Vec::new();
    let mut all_cached = true;
    let mut loaded: Option<Cloud> = None;
    for (h, hand) in labeler.hands.iter().enumerate() {
        let k = key(
            "labels",
            &[
                &prepared.mesh_hash,
                cloud_key,
                &hand.content_hash,
                &json(&labeler.params),
                &json(&scales),
                &seeds.object.to_string(),
                &json(&recipe.objects.density),
            ],
        );
        let (per_scale, cached) = cache.get_or("labels", &k, || {
            if loaded.is_none() {
                loaded = Some(cloud()?);
            }
            let c = loaded.as_ref().unwrap();
            let ctx = &labeler.contexts[h];
            let cell = grid_cell(&hand.model, &labeler.params);
            scales
                .par_iter()
                .enumerate()
                .map(|(i, &s)| {
                    let scene = label_scene(prepared, c, recipe.objects.density, s, cell)?;
                    let mut rng = seed::rng(seeds.labels(&hand.model.name, i));
                    let (grasps, stats) = generate_within(&scene, ctx, &labeler.params, &mut rng, deadline)
                        .map_err(|e| anyhow::Error::new(e).context("labels (objects.timeout_s)"))?;
                    Ok(ScaleLabels { grasps, stats })
                })
                .collect::<anyhow::Result<Vec<_>>>()
        })?;
        all_cached &= cached;
        let mut stats = Stats::default();
        per_scale.iter().for_each(|s| stats.add(&s.stats));
        out.push(HandLabelKey { hand: h, key: k, stats });
    }
    Ok((out, all_cached))
}

/// The example records of one object at scale `i`, every hand in order.
pub fn example_records(
    labeler_hands: &[LoadedHand],
    keys: &[HandLabelKey],
    cache: &Cache,
    object_id: &str,
    seeds: &ObjectSeeds,
    scale_index: usize,
    cloud_points: &[[f64; 3]],
    regions: &[u16],
    part_ids: &[u8],
    scale: f64,
) -> anyhow::Result<Vec<RigidExampleRecord>> {
    let points: Vec<Point3<f64>> = cloud_points.iter().map(|p| Point3::new(p[0] * scale, p[1] * scale, p[2] * scale)).collect();
    let graph = knn_graph(&points, contactforge_stages::rigid::scene::GRAPH_NEIGHBOURS);
    let (lo, hi) = points.iter().fold(([f64::MAX; 3], [f64::MIN; 3]), |(lo, hi), p| {
        ([lo[0].min(p.x), lo[1].min(p.y), lo[2].min(p.z)], [hi[0].max(p.x), hi[1].max(p.y), hi[2].max(p.z)])
    });
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let view = CloudView { points: &points, regions, graph: &graph, extent, moving: (!part_ids.is_empty()).then_some(part_ids) };
    let mut out = Vec::new();
    for hk in keys {
        let hand = &labeler_hands[hk.hand];
        let per_scale: Vec<ScaleLabels> = cache
            .get("labels", &hk.key)
            .ok_or_else(|| anyhow::anyhow!("the cached labels of object {object_id} are missing; delete <run>/cache/labels and rerun"))?;
        let seed_value = seeds.labels(&hand.model.name, scale_index);
        for (e, g) in per_scale[scale_index].grasps.iter().enumerate() {
            let d = dense(g, &view, &hand.model);
            out.push(RigidExampleRecord {
                object_id: object_id.into(),
                scale_index: scale_index as u32,
                hand: hand.model.name.clone(),
                example_index: e as u32,
                seed: seed_value,
                palm_pose: g.palm_pose,
                joint_pos: g.joint_pos.clone(),
                contact_ids: g.contact_ids.clone(),
                fingertip_ids: g.fingertip_ids.clone(),
                contact_points: g.contact_points.clone(),
                contact_normals: g.contact_normals.clone(),
                fingertip_points: g.fingertip_points.clone(),
                forces: g.forces.clone(),
                friction: g.friction,
                wrench: g.wrench,
                target_wrench: g.target_wrench,
                dt: g.dt,
                translation: g.translation,
                rotation: g.rotation,
                target_motion: d.target_motion,
                heatmap: d.heatmap,
                force_map: d.force_map,
                region_mask: d.region_mask,
                hand_points: d.hand_points,
                penetration: g.penetration,
                joint: g.joint.as_ref().map(|j| (j.projection, j.effort, j.displacement)),
                closure_forces: g.closure_forces.clone(),
            });
        }
    }
    Ok(out)
}

pub fn hand_record(h: &LoadedHand) -> HandRecord {
    let m = &h.model;
    let f32s = |v: &[[f64; 3]]| v.iter().map(|p| p.map(|c| c as f32)).collect();
    let link = |l: usize| m.kin.links[l].name.clone();
    HandRecord {
        name: m.name.clone(),
        urdf: h.urdf_in_config.clone(),
        content_hash: h.content_hash.clone(),
        palm_link: link(m.palm),
        joint_names: m.kin.variables.iter().map(|v| v.name.clone()).collect(),
        fingertip_links: m.tips.iter().map(|t| link(t.link)).collect(),
        lower: m.kin.variables.iter().map(|v| v.lower).collect(),
        upper: m.kin.variables.iter().map(|v| v.upper).collect(),
        rest: m.rest.clone(),
        fingertip_radius: m.tips.iter().map(|t| t.radius).collect(),
        fingertip_offsets: m.tips.iter().map(|t| [t.offset.x, t.offset.y, t.offset.z]).collect(),
        pad_normals: m.tips.iter().map(|t| t.pad.map(|(n, _)| [n.x, n.y, n.z]).unwrap_or([0.0; 3])).collect(),
        allowed_collisions: m.exact.allowed.iter().map(|&(a, b, why)| (link(a), link(b), why.as_str().to_string())).collect(),
        config_text: h.sources.config_text.clone(),
        urdf_text: h.sources.urdf_text.clone(),
        mesh_files: h.sources.mesh_files.iter().map(|(f, b)| (f.clone(), b.clone())).collect(),
        points: f32s(&m.cloud.points),
        normals: f32s(&m.cloud.normals),
    }
}

fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("parameters serialize")
}
