//! Heatmaps degraded the way a trained network's output is, to measure recovery on what users
//! feed it rather than on clean labels: blurred over the cloud, binarised, contacts moved a few
//! millimetres along the surface, and a spurious blob where no finger touches.

use crate::rigid::forces::tangent_basis;
use nalgebra::{Point3, Vector3};
use rand::Rng;

/// `passes` rounds of averaging each point with its k-NN graph neighbours, then rescaled so the
/// hottest point is 1 again (a network's smooth, spread-out peaks).
pub fn blur(heat: &[f32], graph: &[Vec<(u32, f64)>], passes: usize) -> Vec<f32> {
    let mut h = heat.to_vec();
    for _ in 0..passes {
        h = graph
            .iter()
            .enumerate()
            .map(|(i, nb)| (h[i] + nb.iter().map(|&(j, _)| h[j as usize]).sum::<f32>()) / (1 + nb.len()) as f32)
            .collect();
    }
    let top = h.iter().copied().fold(0.0f32, f32::max);
    if top > 0.0 {
        h.iter_mut().for_each(|x| *x /= top);
    }
    h
}

/// 1 where `heat >= level`, else 0 (a thresholded segmentation head): flat plateaus instead of
/// peaks.
pub fn binarize(heat: &[f32], level: f32) -> Vec<f32> {
    heat.iter().map(|&x| if x >= level { 1.0 } else { 0.0 }).collect()
}

/// `heat` plus a Gaussian blob of height `peak` and width `sigma` (Euclidean) around `centre`,
/// capped at 1: a spurious contact.
pub fn add_blob(heat: &[f32], points: &[Point3<f64>], centre: &Point3<f64>, sigma: f64, peak: f32) -> Vec<f32> {
    heat.iter()
        .zip(points)
        .map(|(&x, p)| (x + peak * (-(p - centre).norm_squared() / (2.0 * sigma * sigma)).exp() as f32).min(1.0))
        .collect()
}

/// Each contact moved by `distance` in a random direction of its tangent plane, onto the cloud
/// point nearest there (a network's peak a few millimetres off).
pub fn shift_contacts(
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    contacts: &[usize],
    distance: f64,
    rng: &mut impl Rng,
) -> Vec<usize> {
    contacts
        .iter()
        .map(|&c| {
            let (t1, t2) = tangent_basis(&normals[c]);
            let angle = rng.random_range(0.0..std::f64::consts::TAU);
            let goal = points[c] + (t1 * angle.cos() + t2 * angle.sin()) * distance;
            (0..points.len()).min_by(|&a, &b| (points[a] - goal).norm_squared().total_cmp(&(points[b] - goal).norm_squared())).unwrap()
        })
        .collect()
}

/// A cloud point at least `away` from every contact, drawn at random (None when there is none):
/// where a spurious blob goes.
pub fn far_point(points: &[Point3<f64>], contacts: &[usize], away: f64, rng: &mut impl Rng) -> Option<usize> {
    let far: Vec<usize> = (0..points.len()).filter(|&i| contacts.iter().all(|&c| (points[i] - points[c]).norm() >= away)).collect();
    (!far.is_empty()).then(|| far[rng.random_range(0..far.len())])
}

#[cfg(test)]
mod tests {
    use super::*;

    type Graph = Vec<Vec<(u32, f64)>>;

    fn line() -> (Vec<Point3<f64>>, Graph) {
        let points: Vec<Point3<f64>> = (0..50).map(|i| Point3::new(i as f64 * 0.01, 0.0, 0.0)).collect();
        let graph = (0..50u32).map(|i| [i.wrapping_sub(1), i + 1].into_iter().filter(|&j| j < 50).map(|j| (j, 0.01)).collect()).collect();
        (points, graph)
    }

    #[test]
    fn blur_spreads_a_peak_and_keeps_its_top_at_one() {
        let (_, graph) = line();
        let mut heat = vec![0.0f32; 50];
        heat[25] = 1.0;
        let b = blur(&heat, &graph, 3);
        assert_eq!(b.iter().copied().fold(0.0f32, f32::max), 1.0);
        assert!(b[25] == 1.0 && b[24] > 0.0 && b[27] > 0.0 && b[29] == 0.0);
    }

    #[test]
    fn a_shifted_contact_lands_about_its_distance_away_and_a_blob_sits_far_from_contacts() {
        let (points, _) = line();
        let normals = vec![Vector3::z(); 50];
        let mut rng = crate::seed::rng(1);
        for _ in 0..10 {
            let moved = shift_contacts(&points, &normals, &[25], 0.05, &mut rng);
            // Along the line the tangent offset projects to at most 5 cm.
            assert!((points[moved[0]] - points[25]).norm() <= 0.05 + 0.005);
        }
        let far = far_point(&points, &[25], 0.1, &mut rng).unwrap();
        assert!((points[far] - points[25]).norm() >= 0.1);
        let h = add_blob(&[0.0; 50], &points, &points[far], 0.01, 0.8);
        assert!((h[far] - 0.8).abs() < 1e-6 && h[25] < 1e-6);
        assert_eq!(binarize(&h, 0.5).iter().filter(|&&x| x == 1.0).count(), 1);
    }
}
