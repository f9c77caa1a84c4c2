//! Manipulation regions: k-means on ManiFM's features [50 p, n, 10 normalize(p x n)], which
//! groups points that are close and face the same way.

use crate::mesh::{cross, normalized, Vec3};
use crate::seed;
use rand::Rng;

const FEATURES: usize = 9;

fn features(p: Vec3, n: Vec3) -> [f64; FEATURES] {
    let t = normalized(cross(p, n));
    [50.0 * p[0], 50.0 * p[1], 50.0 * p[2], n[0], n[1], n[2], 10.0 * t[0], 10.0 * t[1], 10.0 * t[2]]
}

fn dist2<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Region id per point (0..k).
pub fn regions(points: &[Vec3], normals: &[Vec3], k: usize, seed_value: u64) -> Vec<u16> {
    let x: Vec<[f64; FEATURES]> = points.iter().zip(normals).map(|(&p, &n)| features(p, n)).collect();
    kmeans(&x, k, seed_value)
}

/// Cluster id per row (0..k): k-means++ seeding, Lloyd iterations until assignments settle.
pub(crate) fn kmeans<const D: usize>(x: &[[f64; D]], k: usize, seed_value: u64) -> Vec<u16> {
    let k = k.min(x.len()).max(1);
    let mut rng = seed::rng(seed_value);
    // k-means++: each next centre drawn with probability proportional to squared distance.
    let mut centres = vec![x[rng.random_range(0..x.len())]];
    let mut d2: Vec<f64> = x.iter().map(|p| dist2(p, &centres[0])).collect();
    while centres.len() < k {
        let total: f64 = d2.iter().sum();
        let mut t = rng.random::<f64>() * total;
        let mut pick = x.len() - 1;
        for (i, d) in d2.iter().enumerate() {
            if t < *d {
                pick = i;
                break;
            }
            t -= d;
        }
        centres.push(x[pick]);
        for (i, p) in x.iter().enumerate() {
            d2[i] = d2[i].min(dist2(p, &centres[centres.len() - 1]));
        }
    }
    let mut assign = vec![0u16; x.len()];
    for _ in 0..100 {
        let mut changed = false;
        for (i, p) in x.iter().enumerate() {
            let best = (0..k).min_by(|&a, &b| dist2(p, &centres[a]).total_cmp(&dist2(p, &centres[b]))).unwrap() as u16;
            if best != assign[i] {
                assign[i] = best;
                changed = true;
            }
        }
        let mut sums = vec![[0.0; D]; k];
        let mut counts = vec![0usize; k];
        for (i, p) in x.iter().enumerate() {
            let c = assign[i] as usize;
            counts[c] += 1;
            (0..D).for_each(|f| sums[c][f] += p[f]);
        }
        for c in 0..k {
            if counts[c] > 0 {
                centres[c] = sums[c].map(|s| s / counts[c] as f64);
            }
        }
        if !changed {
            break;
        }
    }
    assign
}
