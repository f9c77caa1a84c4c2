//! Non-maximum suppression on a contact heatmap: the peaks of the heatmap over the cloud's
//! surface graph, hottest first and at most one per neighbourhood, as contact candidates for
//! at most as many fingers as the hand has.
//!
//! Only peaks count: a point is a candidate when no graph neighbour is hotter. Without that
//! rule, a contact suppressed by a hotter one nearby (two fingertips a centimetre or two apart)
//! came back as the hottest point of its bump outside the suppression radius, a shoulder
//! several millimetres off any contact. Ties (a thresholded heatmap's flat plateau) are broken
//! by the heat summed within the suppression radius, which peaks in the plateau's middle.

use nalgebra::Point3;

/// Up to `max_contacts` cloud indices, hottest first: peaks of `heat` over `graph` (each
/// point's neighbours) at least `threshold` hot, each farther than `radius` from every one
/// chosen before it.
pub fn nms(
    points: &[Point3<f64>],
    graph: &[Vec<(u32, f64)>],
    heat: &[f32],
    max_contacts: usize,
    radius: f64,
    threshold: f32,
) -> Vec<usize> {
    // The heat within `radius` of each point hot enough to be picked (those of equal heat are
    // the only ones compared on it).
    let smooth: Vec<f32> = (0..heat.len())
        .map(|i| {
            if heat[i] < threshold {
                return 0.0;
            }
            points.iter().zip(heat).filter(|(p, _)| (*p - points[i]).norm() <= radius).map(|(_, h)| h).sum()
        })
        .collect();
    // Hotter, then more heat around, then the lower index: a strict order, so the result never
    // depends on sort stability, and a plateau no wider than the radius has one peak, its middle.
    let above = |a: usize, b: usize| heat[a].total_cmp(&heat[b]).then(smooth[a].total_cmp(&smooth[b])).then(b.cmp(&a)).is_gt();
    let is_peak = |i: usize| graph.get(i).is_none_or(|nb| nb.iter().all(|&(j, _)| above(i, j as usize)));
    let mut order: Vec<usize> = (0..heat.len()).filter(|&i| heat[i] >= threshold && is_peak(i)).collect();
    order.sort_by(|&a, &b| {
        if above(a, b) {
            std::cmp::Ordering::Less
        } else if above(b, a) {
            std::cmp::Ordering::Greater
        } else {
            std::cmp::Ordering::Equal
        }
    });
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

    type Graph = Vec<Vec<(u32, f64)>>;

    /// Points along a line, each linked to its two neighbours.
    fn line(n: usize, step: f64) -> (Vec<Point3<f64>>, Graph) {
        let points = (0..n).map(|i| Point3::new(i as f64 * step, 0.0, 0.0)).collect();
        let graph = (0..n).map(|i| [i.wrapping_sub(1), i + 1].into_iter().filter(|&j| j < n).map(|j| (j as u32, step)).collect()).collect();
        (points, graph)
    }

    fn bumps(points: &[Point3<f64>], at: &[f64], width: f64) -> Vec<f32> {
        points.iter().map(|p| at.iter().map(|c| (-(p.x - c).powi(2) / (2.0 * width * width)).exp()).fold(0.0, f64::max) as f32).collect()
    }

    #[test]
    fn picks_separated_peaks() {
        let (points, graph) = line(100, 0.01);
        let heat = bumps(&points, &[0.2, 0.7], 0.03);
        let c = nms(&points, &graph, &heat, 4, 0.1, 0.5);
        assert_eq!(c.len(), 2);
        let mut xs: Vec<f64> = c.iter().map(|&i| points[i].x).collect();
        xs.sort_by(f64::total_cmp);
        assert!((xs[0] - 0.2).abs() < 1e-9 && (xs[1] - 0.7).abs() < 1e-9, "{xs:?}");
    }

    #[test]
    fn a_contact_inside_the_radius_of_another_is_not_replaced_by_its_shoulder() {
        // Two contacts 6 cm apart, the radius 10 cm: only the first is a candidate that
        // survives; the second's bump must not give a point on its far shoulder.
        let (points, graph) = line(200, 0.005);
        let heat = bumps(&points, &[0.40, 0.46], 0.03);
        let c = nms(&points, &graph, &heat, 4, 0.1, 0.5);
        for &i in &c {
            let x = points[i].x;
            assert!((x - 0.40).abs() < 1e-9 || (x - 0.46).abs() < 1e-9, "picked {x}, not a contact");
        }
    }

    #[test]
    fn a_plateau_gives_its_middle() {
        // A thresholded bump: flat, about as wide as the suppression radius.
        let (points, graph) = line(100, 0.01);
        let heat: Vec<f32> = points.iter().map(|p| if (0.345..=0.455).contains(&p.x) { 1.0 } else { 0.0 }).collect();
        let c = nms(&points, &graph, &heat, 4, 0.05, 0.5);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((points[c[0]].x - 0.40).abs() <= 0.011, "picked {}", points[c[0]].x);
    }
}
