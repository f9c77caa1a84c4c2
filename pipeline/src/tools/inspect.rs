//! `status` and `inspect`: reading run directories and shards for people.

use crate::kinds::objects::Status;
use crate::rundir::manifest::RunManifest;
use crate::tools::render;
use anyhow::Context;
use contactforge_shards::{AnyRecord, ClothExampleRecord, Kind, MpmExampleRecord, ObjectRecord, RigidExampleRecord, ShardReader};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

pub fn status(run_dir: &Path) -> anyhow::Result<()> {
    let m = RunManifest::load(run_dir)?;
    println!("run {} (recipe {}, {}), code {}", run_dir.display(), m.recipe_name, &m.recipe_hash[..12], m.code_version);
    println!(
        "objects: {} total, {} done, {} failed, {} pending; {}",
        m.objects.len(),
        m.count("done"),
        m.count("failed"),
        m.count("pending"),
        if m.complete { format!("complete, {} shards", m.shards.len()) } else { "incomplete (rerun the same command to resume)".into() }
    );
    let mut per_stage: BTreeMap<&str, BTreeMap<Status, usize>> = BTreeMap::new();
    for o in m.objects.values() {
        for (stage, r) in &o.stages {
            *per_stage.entry(stage).or_default().entry(r.status).or_default() += 1;
        }
    }
    for (stage, counts) in per_stage {
        let parts: Vec<String> = counts.iter().map(|(s, n)| format!("{n} {}", s.as_str())).collect();
        println!("  {stage:<10} {}", parts.join(", "));
    }
    // Objects made with a fallback, which a user should know about without reading run.json.
    for (what, marker) in [
        ("too thin for the inward step in places (their clouds mark those points in thin_points)", "too thin for the"),
        ("without CoACD's decomposition (convex hull of each piece)", "convex hull of each"),
    ] {
        let ids: Vec<&str> =
            m.objects.iter().filter(|(_, o)| o.notes.iter().any(|n| n.contains(marker))).map(|(id, _)| id.as_str()).collect();
        if !ids.is_empty() {
            println!("  {} objects {what}: {}", ids.len(), ids.join(", "));
        }
    }
    let mut per_hand: BTreeMap<&str, contactforge_stages::rigid::Stats> = BTreeMap::new();
    for o in m.objects.values() {
        for (h, st) in &o.labels {
            per_hand.entry(h).or_default().add(st);
        }
    }
    for (h, st) in &per_hand {
        println!(
            "  labels {h}: {} examples from {} palm poses ({:.1} %), {} force closure; IK reached {:.1} % of {} solves",
            st.accepted,
            st.attempts,
            crate::measure::percent(st.accepted, st.attempts),
            st.force_closure,
            crate::measure::percent(st.ik_reached, st.ik_calls),
            st.ik_calls
        );
        if !st.contacts.is_empty() {
            let counts: Vec<String> = st
                .contacts
                .iter()
                .enumerate()
                .filter(|(_, n)| **n > 0)
                .map(|(k, n)| format!("{k}: {n} ({:.0} %)", crate::measure::percent(*n, st.accepted)))
                .collect();
            println!("    contacts per example: {}", counts.join(", "));
        }
        let reasons: Vec<String> = st.rejections().iter().filter(|(_, n)| *n > 0).map(|(r, n)| format!("{r} {n}")).collect();
        if !reasons.is_empty() {
            println!("    rejections (a pose can be counted more than once): {}", reasons.join(", "));
        }
    }
    for (part, jobs) in &m.jobs {
        let done: Vec<_> = jobs.values().filter(|b| b.status == "done").collect();
        let examples: usize = done.iter().map(|b| b.examples).sum();
        let ended: usize = done.iter().map(|b| b.failed_examples.len()).sum();
        let moving: usize = done.iter().map(|b| b.moving).sum();
        let dropped = done.iter().any(|b| b.moving_dropped);
        let moving = match (moving, dropped) {
            (0, _) => String::new(),
            (n, false) => format!(", {n} still moving at the horizon (kept with at_rest false; drop_moving = true leaves them out)"),
            (n, true) => format!(", {n} more still moving at the horizon and left out (drop_moving)"),
        };
        println!("{part}: {} total, {} done; {examples} examples, {ended} ended early{moving}", jobs.len(), done.len());
        for (id, b) in jobs {
            match b.status.as_str() {
                "failed" => println!("FAILED {id} ({}): {}", b.source, b.reason.as_deref().unwrap_or("?")),
                _ => b.failed_examples.iter().for_each(|why| println!("  {id} {why}")),
            }
        }
    }
    for (id, o) in &m.objects {
        if o.status == "failed" {
            println!("FAILED {id} ({}): {}", o.source, o.reason.as_deref().unwrap_or("?"));
        }
    }
    Ok(())
}

/// A record as JSON: its log time, metadata, and each tensor's dtype, shape and sha256.
fn record_json(reader: &ShardReader, index: usize) -> anyhow::Result<serde_json::Value> {
    let record = reader.record(index)?;
    Ok(serde_json::json!({
        "log_time": reader.log_time(index),
        "meta": record.meta,
        "tensors": record.tensors.iter().map(|(k, t)| (k.clone(), serde_json::json!({
            "dtype": t.dtype, "shape": t.shape, "sha256": sha(&t.data),
        }))).collect::<BTreeMap<_, _>>(),
    }))
}

/// `inspect --json --all`: every record of the shard as one JSON line, with its index.
pub fn json_lines(shard: &Path) -> anyhow::Result<()> {
    let reader = ShardReader::open(shard)?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for i in 0..reader.len() {
        let mut v = record_json(&reader, i)?;
        v["index"] = i.into();
        writeln!(out, "{}", serde_json::to_string(&v)?)?;
    }
    Ok(out.flush()?)
}

pub fn inspect(shard: &Path, index: usize, json: bool) -> anyhow::Result<()> {
    let reader = ShardReader::open(shard)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&record_json(&reader, index)?)?);
        return Ok(());
    }
    let record = reader.record(index)?;
    let meta = reader.meta()?;
    println!("shard {}: {} records", shard.display(), reader.len());
    for (k, v) in &meta.entries {
        println!("  {k}: {v}");
    }
    for (name, _) in reader.hands()? {
        println!("  hand attachment: {name}");
    }
    match AnyRecord::decode(&record)? {
        AnyRecord::RigidExample(e) => print_example(&e, index),
        AnyRecord::MpmExample(e) => print_mpm(&e, index),
        AnyRecord::ClothExample(e) => print_cloth(&e, index),
        AnyRecord::Object(o) => print_object(&o, index),
    }
    for (k, t) in &record.tensors {
        println!("  tensor {k:<20} {} {:?}", t.dtype, t.shape);
    }
    Ok(())
}

fn print_example(e: &RigidExampleRecord, index: usize) {
    println!("record {index}: rigid example {} of object {} at scale {} by {}", e.example_index, e.object_id, e.scale_index, e.hand);
    let p = &e.palm_pose;
    println!(
        "  palm        at ({:+.4}, {:+.4}, {:+.4}) m, quaternion xyzw ({:+.3}, {:+.3}, {:+.3}, {:+.3})",
        p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    );
    println!("  joints      {:?}", e.joint_pos.iter().map(|q| (q * 1000.0).round() / 1000.0).collect::<Vec<_>>());
    println!("  friction    {:.3}; penetration {:.3} mm", e.friction, e.penetration * 1e3);
    for k in 0..e.contact_ids.len() {
        let gap: f64 = (0..3).map(|i| (e.fingertip_points[k][i] - e.contact_points[k][i]).powi(2)).sum::<f64>().sqrt();
        let f = e.forces[k];
        println!(
            "  contact {k}   fingertip {} on point {} (gap {:.2} mm), force ({:+.3}, {:+.3}, {:+.3}) N",
            e.fingertip_ids[k],
            e.contact_ids[k],
            gap * 1e3,
            f[0],
            f[1],
            f[2]
        );
    }
    let w = &e.wrench;
    println!("  wrench      force ({:+.3}, {:+.3}, {:+.3}) N, torque ({:+.4}, {:+.4}, {:+.4}) N m", w[0], w[1], w[2], w[3], w[4], w[5]);
    println!("  motion      over {} s: translate {:.3?} m, rotate {:.4?} rad", e.dt, e.translation, e.rotation);
    if let Some(cf) = &e.closure_forces {
        println!("  closure     force closure; certificate forces {:.3?}", cf);
    }
    if let Some((_, effort, dq)) = &e.joint {
        println!("  joint       effort {effort:+.4}, displacement {dq:+.5} over dt");
    }
    let hot = e.heatmap.iter().filter(|&&h| h > 0.5).count();
    println!(
        "  heatmap     {} of {} points above 0.5; region mask covers {}",
        hot,
        e.heatmap.len(),
        e.region_mask.iter().filter(|&&m| m > 0).count()
    );
}

fn print_mpm(e: &MpmExampleRecord, index: usize) {
    println!("record {index}: deformable example {} of body {} ({})", e.example_index, e.body_id, e.source);
    let kind = if e.yield_stress > 0.0 { format!("plastic, yield stress {:.1}", e.yield_stress) } else { "elastic".into() };
    println!("  material    E {:.1}, nu {:.3}, density {}, {kind}; ground friction {:.3}", e.youngs, e.poisson, e.density, e.friction);
    println!("  body        {} particles on a {}^3 grid, dt {:.2e} s, settled in {} steps", e.particles, e.grid, e.dt, e.settle_steps);
    let f = e.force;
    println!(
        "  push        cluster {} ({} particles), peak force ({:+.4}, {:+.4}, {:+.4}) for {:.3} s (half sine)",
        e.pushed_cluster, e.pushed_particles, f[0], f[1], f[2], e.push_duration
    );
    let motion: Vec<f32> =
        e.points.iter().zip(&e.target_points).map(|(a, b)| (0..3).map(|i| (b[i] - a[i]).powi(2)).sum::<f32>().sqrt()).collect();
    let hot: Vec<f32> = motion.iter().zip(&e.heatmap).filter(|(_, &h)| h > 0.0).map(|(m, _)| *m).collect();
    println!(
        "  result      {} steps, {:.3} s, {}; mean point motion {:.2} mm (pushed points {:.2} mm, max {:.2} mm)",
        e.steps,
        e.duration,
        if e.at_rest { "at rest" } else { "still moving at the horizon" },
        1e3 * motion.iter().sum::<f32>() / motion.len().max(1) as f32,
        1e3 * hot.iter().sum::<f32>() / hot.len().max(1) as f32,
        1e3 * motion.iter().cloned().fold(0.0, f32::max)
    );
}

fn print_cloth(e: &ClothExampleRecord, index: usize) {
    println!("record {index}: cloth {} example {} of garment {} ({})", e.motion, e.example_index, e.garment_id, e.source);
    println!(
        "  fabric      density {:.3}, stretch {:.1}, bend {:.2}, friction {:.3} (DiffCloth units)",
        e.density, e.stretch, e.bend, e.friction
    );
    println!(
        "  garment     {} vertices, {} triangles, {:.2} du across; dt {:.4} s, thickness {} du",
        e.vertices, e.triangles, e.garment_size, e.dt, e.thickness
    );
    for (k, (p, m)) in e.grasp_points.iter().zip(&e.grasp_motion).enumerate() {
        println!("  grasp {k}     cloud point {p} (vertex {}), moved ({:+.3}, {:+.3}, {:+.3}) du", e.grasp_vertices[k], m[0], m[1], m[2]);
    }
    let motion: Vec<f32> =
        e.points.iter().zip(&e.target_points).map(|(a, b)| (0..3).map(|i| (b[i] - a[i]).powi(2)).sum::<f32>().sqrt()).collect();
    println!(
        "  result      {} steps, {:.2} s, {}; mean point motion {:.3} du, max {:.3} du",
        e.steps,
        e.duration,
        if e.at_rest { "at rest" } else { "still moving at the horizon" },
        motion.iter().sum::<f32>() / motion.len().max(1) as f32,
        motion.iter().cloned().fold(0.0, f32::max)
    );
}

fn print_object(obj: &ObjectRecord, index: usize) {
    println!("record {index}: object {} at scale {:.4} m", obj.object_id, obj.scale_m);
    println!("  source      {} (sha256 {}..)", obj.source, &obj.source_hash[..12]);
    println!("  remesh      {}; mesh {} vertices, {} faces", obj.remesh_route, obj.mesh_vertices.len(), obj.mesh_faces.len());
    println!("  mass        {:.6} kg, volume {:.3e} m^3, density {}", obj.mass_kg, obj.volume_m3, obj.density);
    println!("  inertia     diag [{:.3e}, {:.3e}, {:.3e}] kg m^2", obj.inertia[0], obj.inertia[4], obj.inertia[8]);
    println!("  pieces      {} convex pieces", obj.piece_vertex_start.len().saturating_sub(1));
    let regions: std::collections::BTreeSet<_> = obj.region_ids.iter().collect();
    println!("  cloud       {} points, {} regions", obj.points.len(), regions.len());
    for i in 0..obj.points.len().min(3) {
        println!("    p[{i}] = {:?}  n = {:?}  region {}", obj.points[i], obj.normals[i], obj.region_ids[i]);
    }
}

fn sha(data: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(data))
}

/// `inspect --png`: draws record `index` (see `render`).
pub fn picture(shard: &Path, index: usize, path: &Path) -> anyhow::Result<()> {
    let reader = ShardReader::open(shard)?;
    let scene = scene(&reader, index).with_context(|| format!("{} record {index}", shard.display()))?;
    render::write_png(&render::render(&scene), path)?;
    println!("wrote {} ({} x {} px: {})", path.display(), render::PANEL * render::VIEWS.len(), render::PANEL, render::VIEWS.join(", "));
    Ok(())
}

/// What `render` draws for record `index` of a shard.
pub fn scene(reader: &ShardReader, index: usize) -> anyhow::Result<render::Scene> {
    Ok(match reader.any_record(index)? {
        AnyRecord::RigidExample(e) => {
            // The example's cloud lives in its object record, earlier in the same shard.
            let object = (0..index)
                .rev()
                .filter(|&i| reader.kind(i) == Some(Kind::Object))
                .map(|i| reader.record(i).and_then(|r| ObjectRecord::from_record(&r)))
                .find(|o| o.as_ref().map_or(true, |o| o.object_id == e.object_id && o.scale_index == e.scale_index))
                .ok_or_else(|| anyhow::anyhow!("no object record for {} before it in the shard", e.object_id))??;
            let biggest = e.forces.iter().map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()).fold(1e-9, f64::max);
            render::Scene {
                arrow_scale: (0.3 * object.scale_m / biggest) as f32,
                arrows: e.contact_points.iter().zip(&e.forces).map(|(p, f)| (p.map(|c| c as f32), f.map(|c| c as f32))).collect(),
                points: object.points,
                heat: e.heatmap,
                context: e.hand_points,
            }
        }
        AnyRecord::MpmExample(e) => {
            let hot: Vec<usize> = (0..e.points.len()).filter(|&i| e.heatmap[i] > 0.0).collect();
            let centroid: [f32; 3] = std::array::from_fn(|a| hot.iter().map(|&i| e.points[i][a]).sum::<f32>() / hot.len().max(1) as f32);
            let norm = (e.force.iter().map(|f| f * f).sum::<f64>()).sqrt().max(1e-12);
            render::Scene {
                arrow_scale: (0.1 / norm) as f32,
                // The arrow ends at the pushed cluster, pointing the way the force pushes.
                arrows: vec![(std::array::from_fn(|a| centroid[a] - (e.force[a] * 0.1 / norm) as f32), e.force.map(|f| f as f32))],
                points: e.points,
                heat: e.heatmap,
                context: e.target_points,
            }
        }
        AnyRecord::ClothExample(e) => {
            // One arrow per grasp, from where it was taken to where it was let go.
            let arrows = e.grasp_points.iter().zip(&e.grasp_motion).map(|(&g, m)| (e.points[g as usize], *m)).collect();
            render::Scene { arrow_scale: 1.0, arrows, points: e.points, heat: e.heatmap, context: e.target_points }
        }
        AnyRecord::Object(o) => render::Scene { points: o.points, heat: vec![], context: vec![], arrows: vec![], arrow_scale: 1.0 },
    })
}
