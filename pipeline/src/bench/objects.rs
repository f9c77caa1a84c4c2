//! `contactforge bench`: the object stages' speed and quality on a folder of meshes, printed
//! side by side with the reference figures from DESIGN.md.

use crate::measure::{cpu_seconds, median};

use crate::input::python;
use crate::run::{run, RunOptions};
use contactforge_stages::decompose::CoacdParams;
use contactforge_stages::mass::mass_properties;
use contactforge_stages::normalize::unit_box;
use contactforge_stages::remesh::{field::point_triangle_distance, remesh, RemeshParams, Route};
use contactforge_stages::surface::{sample, CloudParams};
use contactforge_stages::{validate, Deadline, TriMesh};
use std::path::{Path, PathBuf};

/// Symmetric Hausdorff distance estimated from 2000 surface samples of each mesh.
fn hausdorff(a: &TriMesh, b: &TriMesh) -> f64 {
    one_way(a, b, None).max(one_way(b, a, None))
}

/// The largest distance from points sampled on `from` to `to`, leaving out points within
/// `radius` of `centre` when `skip` is given.
fn one_way(from: &TriMesh, to: &TriMesh, skip: Option<([f64; 3], f64)>) -> f64 {
    let cloud = sample(from, &CloudParams { points: 2000, oversampling: 1, regions: 1, inward_step_m: 0.0 }, 1);
    cloud
        .points
        .iter()
        .filter(|p| skip.is_none_or(|(c, r)| (0..3).map(|k| (p[k] - c[k]).powi(2)).sum::<f64>().sqrt() > r))
        .map(|&p| {
            (0..to.faces.len())
                .map(|f| {
                    let [x, y, z] = to.triangle(f);
                    point_triangle_distance(p, x, y, z)
                })
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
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
    let (mut units, mut originals, mut routes) = (Vec::new(), Vec::new(), Vec::new());
    for f in &files {
        let raw = python::load_mesh(f)?;
        let (mesh, _) = validate::validate(raw, usize::MAX).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?;
        let (unit, _) = unit_box(&mesh);
        let t0 = cpu_seconds(libc::RUSAGE_SELF);
        let out = remesh(&unit, &params, Deadline::none())?;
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
        // The holes below are punched in the kept output, the watertight union of the input's
        // pieces (several shared meshes are overlapping convex parts with inner faces).
        originals.push((f.file_name().unwrap().to_string_lossy().to_string(), out.mesh.clone()));
        units.push(out.mesh);
        routes.push(out.route);
    }
    println!("remesh: median {:.3} CPU-s/object, mean {:.3} (target <= 1.5; ManifoldPlus ~14.7, ratio {:.1}x); median Hausdorff {:.3}% of the diagonal",
        median(cpu.clone()), cpu.iter().sum::<f64>() / cpu.len() as f64, 14.7 / median(cpu.clone()), 100.0 * median(hd));

    let intact: Vec<(&str, &TriMesh)> =
        originals.iter().zip(&routes).filter(|(_, r)| **r == Route::Kept).map(|((name, m), _)| (name.as_str(), m)).collect();
    holes(&intact, HolePlace::Top)?;
    holes(&intact, HolePlace::BottomCentre)?;

    if coacd_objects == 0 {
        // Remesh figures only: CoACD and the end-to-end run need at least one object.
        return Ok(());
    }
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

/// Scan-like holes punched at `place` in every closed mesh (1 % and 5 % of its area), closed by
/// the default route (faired patches, then the winding number where they do not close the mesh),
/// by the winding-number rebuild alone (the route before hole filling) and by the first route's
/// flood fill, against the intact mesh.
/// Besides the whole Hausdorff distance it prints the distance away from the hole (points
/// farther than twice the hole's radius from its centre): a closed surface over a hole cannot
/// know what the scan missed, so where a hole takes a corner or the top of a dome the cap cuts
/// across it, while the rest of the surface must stay where it was.
fn holes(intact: &[(&str, &TriMesh)], place: HolePlace) -> anyhow::Result<()> {
    let default = RemeshParams::default();
    let winding = RemeshParams { fill_holes_up_to: 0.0, ..RemeshParams::default() };
    let flood = RemeshParams { fill_holes_up_to: 0.0, ..RemeshParams::flood_fill() };
    // Every input and output as OBJ files in this folder, to look at.
    let dump = std::env::var_os("CONTACTFORGE_BENCH_DUMP");
    let routes = [("faired fill (default)", &default), ("winding number, no fill", &winding), ("flood fill (first route)", &flood)];
    println!("\nrebuilt inputs: holes punched {} of the {} closed meshes, against the intact mesh", place.describe(), intact.len());
    println!("{:>5} {:>35} {:>35} {:>35}", "hole", routes[0].0, routes[1].0, routes[2].0);
    let head = format!("{:>8} {:>8} {:>8} {:>8}", "haus %", "away %", "vol %", "cpu s");
    println!("{:>5} {head} {head} {head}", "area");
    for fraction in [0.01, 0.05] {
        let mut rows: [Vec<[f64; 4]>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        for &(name, original) in intact {
            // Faces small enough that the hole can have the asked size (the shared meshes
            // include boxes of a dozen faces).
            let fine = original.subdivided(diag(original) / 25.0, 40_000);
            let centre = place.point(&fine);
            let open = fine.with_hole(centre, fraction);
            let volume = mass_properties(original).volume;
            let away = Some((centre, 2.0 * (fraction * original.surface_area() / std::f64::consts::PI).sqrt()));
            if let Some(dir) = &dump {
                write_obj(&Path::new(dir).join(format!("{name}-{fraction}-intact.obj")), original)?;
                write_obj(&Path::new(dir).join(format!("{name}-{fraction}-open.obj")), &open)?;
            }
            let mut default_route = Route::Kept;
            for (i, (row, (route, params))) in rows.iter_mut().zip(routes).enumerate() {
                let t0 = cpu_seconds(libc::RUSAGE_SELF);
                let out = remesh(&open, params, Deadline::none())?;
                let dt = cpu_seconds(libc::RUSAGE_SELF) - t0;
                if i == 0 {
                    default_route = out.route;
                }
                let h = hausdorff(original, &out.mesh) / diag(original);
                let h_away = one_way(original, &out.mesh, away).max(one_way(&out.mesh, original, away)) / diag(original);
                let dv = (mass_properties(&out.mesh).volume - volume) / volume;
                row.push([h, h_away, dv, dt]);
                if let Some(dir) = &dump {
                    let tag = format!("{name}-{fraction}-{}", route.split(' ').next().unwrap_or(route));
                    write_obj(&Path::new(dir).join(format!("{tag}-out.obj")), &out.mesh)?;
                }
            }
            if std::env::var_os("CONTACTFORGE_BENCH_VERBOSE").is_some() {
                let cells = |r: &[f64; 4]| format!("{:>8.3} {:>8.3} {:>8.2} {:>8.3}", 100.0 * r[0], 100.0 * r[1], 100.0 * r[2], r[3]);
                let [a, b, c] = rows.each_ref().map(|r| cells(r.last().unwrap()));
                println!("      {a} {b} {c}  {name} ({} faces; {})", original.faces.len(), default_route.as_str());
            }
        }
        let single: Vec<bool> = intact.iter().map(|(_, m)| pieces(m) == 1).collect();
        let summary = |rows: &[[f64; 4]]| {
            let worst = |k: usize| rows.iter().zip(&single).filter(|(_, one)| k == 2 || **one).map(|(r, _)| r[k].abs()).fold(0.0, f64::max);
            format!(
                "{:>8.3} {:>8.3} {:>8.2} {:>8.3}",
                100.0 * worst(0),
                100.0 * worst(1),
                100.0 * worst(2),
                median(rows.iter().map(|r| r[3]).collect())
            )
        };
        println!(
            "{:>4.0}% {} {} {}   (worst of each, Hausdorff over single-piece meshes; median CPU-s)",
            100.0 * fraction,
            summary(&rows[0]),
            summary(&rows[1]),
            summary(&rows[2])
        );
        // Meshes made of several touching closed pieces keep their shared inner faces in the
        // kept route; a rebuilt surface has none, so their Hausdorff distance measures those
        // inner faces, not the hole. They count for volume only.
        for (label, k) in [("whole Hausdorff", 0), ("away from the hole", 1)] {
            let ok = |rows: &[[f64; 4]]| rows.iter().zip(&single).filter(|(r, one)| **one && r[k] <= 0.01 && r[2].abs() <= 0.03).count();
            let n = single.iter().filter(|s| **s).count();
            println!(
                "       single-piece meshes within Hausdorff <= 1 % ({label}) and volume within 3 %: faired fill {} of {n}, winding {} of {n}, flood fill {} of {n}",
                ok(&rows[0]),
                ok(&rows[1]),
                ok(&rows[2])
            );
        }
        let volume_ok = |rows: &[[f64; 4]]| rows.iter().filter(|r| r[2].abs() <= 0.03).count();
        println!(
            "       volume within 3 %: faired fill {} of {n}, winding {} of {n}, flood fill {} of {n}",
            volume_ok(&rows[0]),
            volume_ok(&rows[1]),
            volume_ok(&rows[2]),
            n = rows[0].len()
        );
    }
    Ok(())
}

/// Where [`holes`] punches its hole.
#[derive(Clone, Copy)]
enum HolePlace {
    /// At the highest vertex: a dome's top or a box's corner, which no cap can give back.
    Top,
    /// At the face nearest the middle of the bottom: where a scanned object stood on its
    /// turntable or table, the commonest hole in real scans.
    BottomCentre,
}

impl HolePlace {
    fn describe(self) -> &'static str {
        match self {
            HolePlace::Top => "at the highest vertex",
            HolePlace::BottomCentre => "in the middle of the bottom",
        }
    }

    fn point(self, m: &TriMesh) -> [f64; 3] {
        match self {
            HolePlace::Top => m.vertices.iter().copied().max_by(|a, b| a[2].total_cmp(&b[2])).unwrap_or([0.0; 3]),
            HolePlace::BottomCentre => {
                // The vertex nearest the middle of the bounding box's bottom (on a torus or a
                // bottle with a hollow base that middle is off the surface).
                let (lo, hi) = m.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
                let aim = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]];
                let d2 = |v: &[f64; 3]| (0..3).map(|k| (v[k] - aim[k]).powi(2)).sum::<f64>();
                m.vertices.iter().copied().min_by(|a, b| d2(a).total_cmp(&d2(b))).unwrap_or(aim)
            }
        }
    }
}

/// Connected pieces of the welded mesh.
fn pieces(m: &TriMesh) -> usize {
    m.welded().face_pieces().1
}

/// A mesh as Wavefront OBJ text (for looking at a bench case in a viewer).
fn write_obj(path: &Path, m: &TriMesh) -> anyhow::Result<()> {
    use std::fmt::Write;
    let mut text = String::new();
    for v in &m.vertices {
        writeln!(text, "v {} {} {}", v[0], v[1], v[2])?;
    }
    for t in &m.faces {
        writeln!(text, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
    }
    Ok(std::fs::write(path, text)?)
}

fn diag(m: &TriMesh) -> f64 {
    let (lo, hi) = m.bounds().unwrap();
    ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt()
}
