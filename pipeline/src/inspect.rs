//! `status` and `inspect`: reading run directories and shards for people.

use crate::manifest::RunManifest;
use crate::objects::Status;
use contactforge_shards::{ObjectRecord, ShardReader};
use std::collections::BTreeMap;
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
    for (id, o) in &m.objects {
        if o.status == "failed" {
            println!("FAILED {id} ({}): {}", o.source, o.reason.as_deref().unwrap_or("?"));
        }
    }
    Ok(())
}

pub fn inspect(shard: &Path, index: usize, json: bool) -> anyhow::Result<()> {
    let reader = ShardReader::open(shard)?;
    let record = reader.record(index)?;
    let obj = ObjectRecord::from_record(&record)?;
    if json {
        let v = serde_json::json!({
            "global_index": reader.global_index(index),
            "meta": record.meta,
            "tensors": record.tensors.iter().map(|(k, t)| (k.clone(), serde_json::json!({
                "dtype": t.dtype, "shape": t.shape, "sha256": sha(&t.data),
            }))).collect::<BTreeMap<_, _>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let meta = reader.meta()?;
    println!("shard {}: {} records", shard.display(), reader.len());
    for (k, v) in &meta.entries {
        println!("  {k}: {v}");
    }
    println!("record {index} (global {}): object {} at scale {:.4} m", reader.global_index(index).unwrap_or(0), obj.object_id, obj.scale_m);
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
    for (k, t) in &record.tensors {
        println!("  tensor {k:<20} {} {:?}", t.dtype, t.shape);
    }
    Ok(())
}

fn sha(data: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(data))
}
