//! Push a rope with MLS-MPM: the body settles on the ground, one cluster of its surface is
//! pushed, and the label is the cloud before and after, with the push as heatmap and force map.
//!
//! `cargo run --release -p contactforge-stages --example push_rope`

use contactforge_stages::mpm::labels::{body, generate, rope_mesh, MpmParams};

fn main() -> anyhow::Result<()> {
    // A small, quick setting: 3,000 particles, two pushes.
    let params = MpmParams {
        particles: 3000,
        examples: 2,
        materials: 1,
        points: 512,
        clusters: 24,
        horizon: 0.15,
        settle_time: 0.1,
        // A soft rope, so that each push visibly dents or drags it: a stiff one pressed down
        // into the table barely dents, since the push's strength is bounded by the speed its
        // sideways part may give the body (`max_push_speed`).
        youngs: [50.0, 500.0],
        ..MpmParams::default()
    };
    let rope = body(&rope_mesh(1.6, 0.12), &params, 5).map_err(|e| anyhow::anyhow!("rope: {e}"))?;
    let labels = generate(&rope, &params, 9);
    println!("{} particles, {} pushes ({} failed)", rope.positions.len(), labels.examples.len(), labels.failures.len());
    for x in &labels.examples {
        let hot: Vec<usize> = (0..x.heatmap.len()).filter(|&i| x.heatmap[i] > 0.0).collect();
        let moved = |i: usize| (0..3).map(|a| (x.target[i][a] - x.initial[i][a]).powi(2)).sum::<f32>().sqrt();
        let pushed = hot.iter().map(|&i| moved(i)).sum::<f32>() / hot.len().max(1) as f32;
        let rest =
            (0..x.heatmap.len()).filter(|i| x.heatmap[*i] == 0.0).map(moved).sum::<f32>() / (x.heatmap.len() - hot.len()).max(1) as f32;
        println!(
            "  push {}: force {:.3?}, pushed points moved {pushed:.4}, the others {rest:.4} (domain units), at rest: {}",
            x.example_index, x.force, x.at_rest
        );
        anyhow::ensure!(pushed > 1e-4, "the pushed cluster did not move");
    }
    Ok(())
}
