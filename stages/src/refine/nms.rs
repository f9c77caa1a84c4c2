//! Non-maximum suppression on a contact heatmap: the hottest points, at most one per
//! neighbourhood, as contact candidates for at most as many fingers as the hand has.

use nalgebra::Point3;

/// Up to `max_contacts` cloud indices, hottest first: each above `threshold` and farther than
/// `radius` from every one chosen before it.
pub fn nms(points: &[Point3<f64>], heat: &[f32], max_contacts: usize, radius: f64, threshold: f32) -> Vec<usize> {
    let mut order: Vec<usize> = (0..heat.len()).filter(|&i| heat[i] >= threshold).collect();
    // Hottest first; ties by index, so the result never depends on sort stability.
    order.sort_by(|&a, &b| heat[b].total_cmp(&heat[a]).then(a.cmp(&b)));
    let mut chosen: Vec<usize> = Vec::new();
    for i in order {
        if chosen.len() == max_contacts {
            break;
        }
        if chosen.iter().all(|&c| (points[c] - points[i]).norm() > radius) {
            chosen.push(i);
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_separated_peaks() {
        let points: Vec<Point3<f64>> = (0..100).map(|i| Point3::new(i as f64 * 0.01, 0.0, 0.0)).collect();
        // Two bumps, at 0.2 and 0.7.
        let heat: Vec<f32> =
            points.iter().map(|p| ((-(p.x - 0.2).powi(2) / 0.002).exp() + (-(p.x - 0.7).powi(2) / 0.002).exp()) as f32).collect();
        let c = nms(&points, &heat, 4, 0.1, 0.5);
        assert_eq!(c.len(), 2);
        assert!((points[c[0]].x - 0.2).abs() < 1e-9 || (points[c[0]].x - 0.7).abs() < 1e-9);
        assert!((points[c[0]].x - points[c[1]].x).abs() > 0.4);
    }
}
