//! `contactforge bench`: the object stages' speed and quality on a folder of meshes, printed
//! side by side with the reference figures from DESIGN.md.

use crate::measure::{cpu_seconds, median};

use crate::input::python;
use crate::run::{run, RunOptions};
use contactforge_stages::decompose::CoacdParams;
use contactforge_stages::normalize::unit_box;
use contactforge_stages::remesh::{field::point_triangle_distance, remesh, RemeshParams};
use contactforge_stages::surface::{sample, CloudParams};
use contactforge_stages::{validate, TriMesh};
use std::path::{Path, PathBuf};

/// Symmetric Hausdorff distance estimated from 2000 surface samples of each mesh.
fn hausdorff(a: &TriMesh, b: &TriMesh) -> f64 {
    let one_way = |from: &TriMesh, to: &TriMesh| {
        let cloud = sample(from, &CloudParams { points: 2000, oversampling: 1, regions: 1, inward_step_m: 0.0 }, 1);
        cloud
            .points
            .iter()
            .map(|&p| {
                (0..to.faces.len())
                    .map(|f| {
                        let [x, y, z] = to.triangle(f);
                        point_triangle_distance(p, x, y, z)
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    };
    one_way(a, b).max(one_way(b, a))
}

pub fn bench(meshes: &Path, coacd_objects: usize) -> anyhow::Result<()> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(meshes)?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().and_then(|e| e.to_str()).is_some_and(|e| python::SUPPORTED.contains(&e.to_ascii_lowercase().as_str())))
        .collect();
    files.sort();
    anyhow::ensure!(!files.is_empty(), "no meshes in {}", meshes.display());
    let params = RemeshParams::default();
    println!("remesh (sequential, process CPU time, defaults: resolution {}, budget {} faces)", params.resolution, params.face_budget);
    println!("{:<32} {:>8} {:>8} {:>8} {:>10} {:>9}", "mesh", "route", "faces in", "out", "cpu s", "hausdorff");
    let (mut cpu, mut hd) = (Vec::new(), Vec::new());
    let mut units = Vec::new();
    for f in &files {
        let raw = python::load_mesh(f)?;
        let (mesh, _) = validate::validate(raw, usize::MAX).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
        let (unit, _) = unit_box(&mesh);
        let t0 = cpu_seconds(libc::RUSAGE_SELF);
        let out = remesh(&unit, &params)?;
        let dt = cpu_seconds(libc::RUSAGE_SELF) - t0;
        let h = hausdorff(&unit, &out.mesh) / diag(&unit);
        println!(
            "{:<32} {:>8} {:>8} {:>8} {:>10.3} {:>8.3}%",
            f.file_name().unwrap().to_string_lossy(),
            format!("{:?}", out.route).to_lowercase(),
            unit.faces.len(),
            out.mesh.faces.len(),
            dt,
            100.0 * h
        );
        cpu.push(dt);
        hd.push(h);
        units.push(out.mesh);
    }
    println!("remesh: median {:.3} CPU-s/object, mean {:.3} (target <= 1.5; ManifoldPlus ~14.7, ratio {:.1}x); median Hausdorff {:.3}% of the diagonal",
        median(cpu.clone()), cpu.iter().sum::<f64>() / cpu.len() as f64, 14.7 / median(cpu.clone()), 100.0 * median(hd));

    let coacd = CoacdParams::default();
    let lib = python::coacd_library()?;
    println!(
        "\nCoACD (defaults: threshold {}, resolution {}, mcts {}/{}/{}, 1 OpenMP thread) on the first {coacd_objects} meshes",
        coacd.threshold, coacd.resolution, coacd.mcts_nodes, coacd.mcts_iterations, coacd.mcts_max_depth
    );
    let mut ccpu = Vec::new();
    for (f, m) in files.iter().zip(&units).take(coacd_objects) {
        let t0 = cpu_seconds(libc::RUSAGE_CHILDREN);
        let pieces = crate::kinds::coacd_worker::decompose_with_timeout(m, &coacd, &lib, 1800.0)?;
        let dt = cpu_seconds(libc::RUSAGE_CHILDREN) - t0;
        println!("{:<32} {:>4} pieces {:>9.1} CPU-s", f.file_name().unwrap().to_string_lossy(), pieces.len(), dt);
        ccpu.push(dt);
    }
    println!("CoACD: median {:.1} CPU-s/object (reference: 109 CPU-s median at these settings)", median(ccpu));

    // End to end on the same subset, all cores, fresh cache.
    let dir = std::env::temp_dir().join(format!("contactforge-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let subset: Vec<String> =
        files.iter().take(coacd_objects).map(|f| format!("{:?}", f.canonicalize().unwrap().to_string_lossy())).collect();
    let recipe_text = format!("name = \"bench\"\n[[sources]]\nfiles = [{}]\n", subset.join(", "));
    let recipe_path = dir.join("bench.toml");
    std::fs::create_dir_all(&dir)?;
    std::fs::write(&recipe_path, recipe_text)?;
    let t = std::time::Instant::now();
    let s = run(&recipe_path, &RunOptions { out: Some(dir.join("run")), threads: 0, slice: crate::rundir::layout::Slice::WHOLE })?;
    let wall = t.elapsed().as_secs_f64();
    println!(
        "\nend to end ({} objects, {} records, all cores): {:.1} s wall, {:.0} objects/hour",
        s.ok,
        s.records,
        wall,
        s.ok as f64 / wall * 3600.0
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn diag(m: &TriMesh) -> f64 {
    let (lo, hi) = m.bounds().unwrap();
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt()
}
