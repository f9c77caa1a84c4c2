//! `contactforge bench-labels`: rigid label generation speed per hand from preprocessed
//! objects, fingertip IK success on FK-reachable targets, and PyBullet's IK on the same targets
//! (the way ManiFM used it), printed side by side.

use crate::input::hands::{self, LoadedHand};
use crate::input::recipe::Recipe;
use crate::input::sources;
use crate::kinds::objects::prepare;
use crate::measure::cpu_seconds;
use anyhow::Context;
use contactforge_stages::hand::ik::{self, IkParams};
use contactforge_stages::object::{self, Cloud, ObjectSeeds, Prepared};
use contactforge_stages::rigid::{dense, generate, grid_cell, HandContext, LabelParams, Stats};
use contactforge_stages::seed;
use nalgebra::Point3;
use rand::Rng;
use std::path::{Path, PathBuf};

pub struct BenchLabels {
    pub meshes: PathBuf,
    pub objects: usize,
    pub hands: Vec<PathBuf>,
    pub examples: usize,
    pub ik_targets: usize,
}

pub struct Preprocessed {
    pub id: String,
    pub prepared: Prepared,
    pub cloud: Cloud,
}

/// The first `count` .obj meshes of a folder through the object stages (default settings, no
/// CoACD; the same `prepare` and cloud functions a run calls): what the label and refinement
/// benches start from, not timed. An object the stages refuse (say, too thin) is skipped, said
/// and counted, and the bench goes on with the rest.
pub fn preprocess(meshes: &Path, count: usize) -> anyhow::Result<(Recipe, Vec<Preprocessed>)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(meshes)
        .with_context(|| format!("cannot read the mesh folder {}", meshes.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "obj"))
        .collect();
    files.sort();
    files.truncate(count);
    anyhow::ensure!(!files.is_empty(), "no .obj meshes in {}", meshes.display());
    let list: Vec<String> =
        files.iter().map(|f| format!("{:?}", f.canonicalize().unwrap_or_else(|_| f.clone()).to_string_lossy())).collect();
    let recipe = Recipe::parse(&format!("name = \"bench\"\n[[sources]]\nfiles = [{}]\n", list.join(", ")))?;
    let objects = preprocess_recipe(&recipe)?;
    anyhow::ensure!(!objects.is_empty(), "every mesh in {} was refused by the object stages", meshes.display());
    Ok((recipe, objects))
}

/// Every object of a recipe's sources through the object stages, as [`preprocess`] does.
pub fn preprocess_recipe(recipe: &Recipe) -> anyhow::Result<Vec<Preprocessed>> {
    let mut objects = Vec::new();
    let mut skipped = Vec::new();
    for spec in sources::expand(recipe)? {
        match prepare(&spec, recipe) {
            Ok(prepared) => {
                let seeds = ObjectSeeds::new(recipe.seed, &spec.id);
                let cloud = object::cloud(&prepared, &recipe.cloud, &seeds, &seeds.sizes(&recipe.scales));
                objects.push(Preprocessed { id: spec.id.clone(), prepared, cloud });
            }
            Err(e) => {
                println!("skipped {}: {e:#}", spec.source);
                skipped.push(spec.id);
            }
        }
    }
    println!("objects: {} measured, {} skipped (refused by the object stages)", objects.len(), skipped.len());
    Ok(objects)
}

pub fn bench_labels(b: &BenchLabels) -> anyhow::Result<()> {
    let (recipe, objects) = preprocess(&b.meshes, b.objects)?;
    let scales = [0.08, 0.15, 0.25];
    println!(
        "rigid labels: {} objects x {} scales {:?} m, {} examples wanted each, one thread",
        objects.len(),
        scales.len(),
        scales,
        b.examples
    );
    println!("(per example: palm pose, IK, penetration and self-collision checks, forces, wrench, motion, heatmaps, hand points)");

    let params = LabelParams { examples: b.examples, ..LabelParams::default() };
    let mut loaded = Vec::new();
    for h in &b.hands {
        loaded.push(hands::load(h)?);
    }
    for hand in &loaded {
        bench_hand(hand, &objects, &scales, &params, &recipe)?;
    }
    if let Some(leap) = loaded.iter().find(|h| h.model.name == "leap_hand") {
        ik_versus_pybullet(leap, b.ik_targets)?;
    } else {
        println!("\n(no leap_hand among the hands: IK comparison with PyBullet skipped)");
    }
    Ok(())
}

fn bench_hand(hand: &LoadedHand, objects: &[Preprocessed], scales: &[f64], params: &LabelParams, recipe: &Recipe) -> anyhow::Result<()> {
    // The same objects twice, one after the other: the exact judge (what runs use), then the
    // collision samples alone (the first wave's judge), whose labels the exact judge re-checks.
    let exact = label_all(hand, objects, scales, params, recipe)?;
    let sampled = label_all(hand, objects, scales, &LabelParams { sampled_judge_only: true, ..params.clone() }, recipe)?;
    let name = &hand.model.name;
    let target = if name == "leap_hand" { " (target >= 100)" } else { "" };
    println!(
        "\n{name}: {} valid examples in {:.2} CPU-s = {:.1} examples per CPU-second with the exact judge{target}",
        exact.produced,
        exact.cpu,
        exact.produced as f64 / exact.cpu
    );
    println!(
        "  samples alone: {} examples in {:.2} CPU-s = {:.1} per CPU-second (exact / sampled speed {:.2}); {} of them ({:.1} %) go deeper than 1 mm on the exact geometry (deepest {:.2} mm)",
        sampled.produced,
        sampled.cpu,
        sampled.produced as f64 / sampled.cpu,
        (exact.produced as f64 / exact.cpu) / (sampled.produced as f64 / sampled.cpu),
        sampled.too_deep,
        crate::measure::percent(sampled.too_deep as u64, sampled.produced as u64),
        sampled.deepest * 1e3
    );
    let stats = &exact.stats;
    println!(
        "  force closure: {} of the examples ({:.1} %)",
        stats.force_closure,
        crate::measure::percent(stats.force_closure, stats.accepted)
    );
    println!(
        "  palm poses tried {}, accepted {} ({:.1} %); label IK: {} solves, {:.1} % within 5 mm, {:.1} iterations each",
        stats.attempts,
        stats.accepted,
        crate::measure::percent(stats.accepted, stats.attempts),
        stats.ik_calls,
        crate::measure::percent(stats.ik_reached, stats.ik_calls),
        stats.ik_iterations as f64 / stats.ik_calls.max(1) as f64
    );
    println!("  rejections: {}", stats.rejections().iter().map(|(r, n)| format!("{r} {n}")).collect::<Vec<_>>().join(", "));
    Ok(())
}

struct Labelled {
    produced: usize,
    cpu: f64,
    stats: Stats,
    /// Labels deeper than 1 mm on the exact geometry, and the deepest (m).
    too_deep: usize,
    deepest: f64,
}

fn label_all(
    hand: &LoadedHand,
    objects: &[Preprocessed],
    scales: &[f64],
    params: &LabelParams,
    recipe: &Recipe,
) -> anyhow::Result<Labelled> {
    let ctx = HandContext::new(&hand.model, params);
    let mut out = Labelled { produced: 0, cpu: 0.0, stats: Stats::default(), too_deep: 0, deepest: 0.0 };
    let all: Vec<usize> = (0..hand.model.kin.links.len()).collect();
    for o in objects {
        for (i, &s) in scales.iter().enumerate() {
            let scene = object::label_scene(&o.prepared, &o.cloud, recipe.objects.density, s, grid_cell(&hand.model, params))?;
            let t0 = cpu_seconds(libc::RUSAGE_THREAD);
            let mut rng = seed::rng(seed::derive(1, &[&o.id, &i.to_string()]));
            let (grasps, st) = generate(&scene, &ctx, params, &mut rng);
            let view = scene.view();
            for g in &grasps {
                std::hint::black_box(dense(g, &view, &hand.model));
            }
            out.cpu += cpu_seconds(libc::RUSAGE_THREAD) - t0;
            // Not timed: the exact depth of every label.
            for g in &grasps {
                let pose = contactforge_stages::rigid::palm_isometry(&g.palm_pose);
                let world: Vec<_> = hand.model.poses(&g.joint_pos).into_iter().map(|p| pose * p).collect();
                let d = contactforge_stages::rigid::exact::object_depth(&scene, &hand.model, &world, &all);
                out.deepest = out.deepest.max(d);
                out.too_deep += usize::from(d > 1e-3);
            }
            out.produced += grasps.len();
            out.stats.add(&st);
        }
    }
    Ok(out)
}

/// FK-reachable targets: random joint values within limits, one fingertip target per finger.
fn ik_versus_pybullet(hand: &LoadedHand, count: usize) -> anyhow::Result<()> {
    let m = &hand.model;
    let mut rng = seed::rng(42);
    let mid = m.kin.mid_pose();
    let params = IkParams::default();
    // Targets in the URDF root frame (PyBullet's base frame) and in the palm frame (ours).
    let palm_in_root = m.kin.link_poses(&mid)[m.palm];
    let mut targets = Vec::new();
    for _ in 0..count {
        let q: Vec<f64> = m.kin.variables.iter().map(|v| rng.random_range(v.lower..=v.upper)).collect();
        let poses = m.poses(&q);
        for (g, group) in m.groups.iter().enumerate() {
            for &t in &group.tips {
                targets.push((g, t, m.tip_position(&poses, t)));
            }
        }
    }
    let (mut reached, mut errors) = (0usize, Vec::new());
    let c0 = cpu_seconds(libc::RUSAGE_THREAD);
    for (g, t, p) in &targets {
        let sol = ik::solve(m, &m.groups[*g].vars, &[(*t, *p)], &mid, &params, &mut rng);
        reached += usize::from(sol.error <= 5e-3);
        errors.push(sol.error);
    }
    let ours_cpu = cpu_seconds(libc::RUSAGE_THREAD) - c0;
    let ours_ms = ours_cpu * 1e3 / targets.len() as f64;
    let ours_yield = reached as f64 / targets.len() as f64;
    println!("\nfingertip IK on {} FK-reachable leap_hand targets (start: mid-range pose)", targets.len());
    println!(
        "  contactforge DLS: {:.1} % within 5 mm, {:.3} ms per solve (median error {:.2e} m)",
        100.0 * ours_yield,
        ours_ms,
        crate::measure::median(errors)
    );

    // The same targets through PyBullet, as ManiFM called it.
    let job = serde_json::json!({
        "urdf": hand.urdf.canonicalize()?.to_string_lossy(),
        "joints": m.kin.variables.iter().map(|v| &v.name).collect::<Vec<_>>(),
        "lower": m.kin.variables.iter().map(|v| v.lower).collect::<Vec<_>>(),
        "upper": m.kin.variables.iter().map(|v| v.upper).collect::<Vec<_>>(),
        "tips": targets.iter().map(|(_, t, _)| m.kin.links[m.tips[*t].link].name.clone()).collect::<Vec<_>>(),
        "targets": targets.iter().map(|(_, _, p)| { let r = palm_in_root * Point3::from(p.coords); [r.x, r.y, r.z] }).collect::<Vec<_>>(),
    });
    let r = match crate::bench::reference_script("bench_pybullet_ik.py", &job)? {
        Ok(r) => r,
        Err(why) => {
            println!("  PyBullet: not measured ({why}); scripts/bench.sh installs it");
            return Ok(());
        }
    };
    let pb_yield = r["within_5mm"].as_f64().unwrap_or(0.0);
    let pb_ms = r["ms_per_solve"].as_f64().unwrap_or(f64::NAN);
    println!("  PyBullet calculateInverseKinematics (1000 iterations, residual 1e-4, mid-range rest pose): {:.1} % within 5 mm, {:.3} ms per solve", 100.0 * pb_yield, pb_ms);
    println!("  ratios: yield {:.2}x, time per solve {:.1}x faster", ours_yield / pb_yield.max(1e-9), pb_ms / ours_ms);
    Ok(())
}
