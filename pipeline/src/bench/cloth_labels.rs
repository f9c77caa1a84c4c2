//! The cost and accuracy of labelled cloth examples (part of `bench-cloth`): CPU-s per labelled
//! drag or fold at the recipe's defaults and at the legacy settings, the share that ends at
//! rest, and a convergence check of the defaults against a reference with a quarter of the time
//! step and three times the solver iterations, on the same examples.

use crate::measure::{distance, mean_and_p95, one_thread_pool, percent, split_by_work, thread_cpu_seconds};
use contactforge_stages::cloth::labels::{convergence_pairs, generate, ClothLabels, ClothParams, Garment, Motion};
use contactforge_stages::cloth::{ClothMesh, Settings};

/// Examples per garment, each with its own fabric (the recipe shares one per ten examples; a
/// fabric per example samples the fabric ranges instead of one draw).
pub const EXAMPLES: usize = 4;

pub struct Cost {
    pub per_example: f64,
    pub at_rest: usize,
    pub examples: usize,
    pub failures: usize,
}

/// One garment's labels at `params` on one thread, one fabric per example, with the CPU-s per
/// example (settles counted at the recipe's one per `examples / materials`).
fn label(garment: &Garment, params: &ClothParams, recipe: &ClothParams, examples: usize, seed: u64) -> anyhow::Result<(ClothLabels, f64)> {
    let probe = ClothParams { examples, materials: examples, ..params.clone() };
    let (out, seconds) = one_thread_pool()?.install(|| {
        let t = thread_cpu_seconds();
        let out = generate(garment, &probe, seed);
        (out, thread_cpu_seconds() - t)
    });
    let (settle_s, examples_s) = split_by_work(seconds, out.settle_vertex_steps, out.example_vertex_steps);
    let per_settle = settle_s / examples.max(1) as f64;
    let per_example = per_settle * recipe.materials as f64 / recipe.examples as f64 + examples_s / examples.max(1) as f64;
    Ok((out, per_example))
}

/// CPU-s per labelled example over `garments` at `params`, with every garment's labels.
pub fn cost(garments: &[Garment], params: &ClothParams, examples: usize) -> anyhow::Result<(Cost, Vec<ClothLabels>)> {
    let recipe = ClothParams::default();
    let mut total = Cost { per_example: 0.0, at_rest: 0, examples: 0, failures: 0 };
    let mut all = Vec::new();
    for (i, g) in garments.iter().enumerate() {
        // A seed per garment, so the garments between them draw both drags and folds.
        let (out, per_example) = label(g, params, &recipe, examples, 2 + i as u64)?;
        total.per_example += per_example / garments.len() as f64;
        total.examples += out.examples.len();
        total.failures += out.failures.len();
        total.at_rest += out.examples.iter().filter(|x| x.at_rest).count();
        all.push(out);
    }
    Ok((total, all))
}

/// Target-cloud differences (per point, as a fraction of the garment's size) between each
/// example and its run at the simulator settings `other`, all together and by motion.
struct Differences {
    /// Per point, over every example compared, then over drags and over folds.
    all: Vec<f64>,
    drags: Vec<f64>,
    folds: Vec<f64>,
    compared: usize,
    /// The runs at `other` that ended early.
    failed: Vec<String>,
}

fn differences(garments: &[Garment], params: &ClothParams, other: &Settings) -> anyhow::Result<Differences> {
    let mut d = Differences { all: Vec::new(), drags: Vec::new(), folds: Vec::new(), compared: 0, failed: Vec::new() };
    for (i, g) in garments.iter().enumerate() {
        let pairs = one_thread_pool()?.install(|| convergence_pairs(g, params, other, 2 + i as u64));
        for pair in pairs {
            match pair.reference {
                Ok(fine) => {
                    d.compared += 1;
                    let points: Vec<f64> = pair.example.target.iter().zip(&fine.target).map(|(p, q)| distance(p, q) / g.size).collect();
                    match pair.example.motion {
                        Motion::Drag => d.drags.extend(&points),
                        Motion::Fold => d.folds.extend(&points),
                    }
                    d.all.extend(points);
                }
                Err(reason) => d.failed.push(format!("{} example {}: {reason}", g.name, pair.example.index)),
            }
        }
    }
    Ok(d)
}

impl Differences {
    /// "mean %, p95 %" of all points, then of drags and folds.
    fn summary(&mut self) -> String {
        let part = |v: &mut Vec<f64>| {
            if v.is_empty() {
                return "none".to_string();
            }
            let (mean, p95) = mean_and_p95(v);
            format!("{:.2} % mean, {:.2} % p95", 100.0 * mean, 100.0 * p95)
        };
        let (all, drags, folds) = (part(&mut self.all), part(&mut self.drags), part(&mut self.folds));
        format!("{all} (drags {drags}; folds {folds})")
    }
}

/// Prints the cost, at-rest share and convergence of the cloth labels on `garments` (name, mesh).
pub fn label_cost(garments: &[(String, ClothMesh)], examples: usize, convergence: bool) -> anyhow::Result<()> {
    let defaults = ClothParams::default();
    let list: Vec<Garment> = garments.iter().map(|(name, mesh)| Garment::new(name, mesh.clone(), defaults.points, 1)).collect();
    println!(
        "\nlabels: {} garment(s) x {examples} drags and folds, a fabric each, one thread; settles counted at the recipe's one fabric per {} examples",
        list.len(),
        defaults.examples / defaults.materials
    );
    for (name, _) in garments {
        println!("  {name}");
    }
    let (new, labelled) = cost(&list, &defaults, examples)?;
    let (old, _) = cost(&list, &ClothParams::legacy(), examples)?;
    let line = |name: &str, c: &Cost| {
        println!(
            "  {name}: {:.2} CPU-s per labelled example; at rest {}/{} ({:.0} %); {} ended early",
            c.per_example,
            c.at_rest,
            c.examples,
            percent(c.at_rest, c.examples),
            c.failures
        )
    };
    line("defaults (target <= 1.5 CPU-s, >= 95 % at rest)", &new);
    line("legacy (1.5 s after the release, rest judged per step, undamped release, elastic self-contact)", &old);
    println!("  ratio legacy / defaults: {:.2}x per labelled example", old.per_example / new.per_example);
    println!("  (an example that ends early is cheap: compare costs where as many finish)");
    for (g, out) in list.iter().zip(&labelled) {
        for x in out.examples.iter().filter(|x| !x.at_rest) {
            println!("    still moving: {} example {} ({}, {:.1} s)", g.name, x.index, x.motion.name(), x.duration);
        }
        for (i, reason) in &out.failures {
            println!("    ended early: {} example {i}: {reason}", g.name);
        }
    }
    if convergence {
        let reference =
            Settings { dt: defaults.settings.dt / 4.0, iterations: defaults.settings.iterations * 3, ..defaults.settings.clone() };
        let probe = ClothParams { examples, materials: 1, ..defaults.clone() };
        let mut fine = differences(&list, &probe, &reference)?;
        let (n, summary) = (fine.compared, fine.summary());
        println!(
            "  convergence against dt/4 and 3x iterations ({n} examples, each from the same settled garment): target clouds differ by {summary} of the garment's size"
        );
        for f in &fine.failed {
            println!("    reference ended early: {f}");
        }
        // The same examples with one more iteration per step: no setting anyone would call less
        // accurate, so what it changes is how far the labels' motion amplifies a perturbation
        // of the solve (folds swing and drop a flap, and where it lands is sensitive).
        let nudged = Settings { iterations: defaults.settings.iterations + 1, ..defaults.settings.clone() };
        let mut floor = differences(&list, &probe, &nudged)?;
        let (n, summary) = (floor.compared, floor.summary());
        println!("  sensitivity floor, one more iteration per step ({n} examples): {summary}");
    }
    Ok(())
}
