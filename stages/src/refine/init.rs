//! Palm pose initialization: for each assignment of fingertips to contact points, fit the
//! rest-pose fingertip centres to the contacts (Kabsch, with the palm anchored behind the
//! contacts along their mean normal so one or two contacts still fix a pose), and score the
//! result by the soft IoU between a Gaussian heatmap at the fitted fingertips and the input one.

use crate::hand::HandModel;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// An initial palm pose for refinement and the fingertip assigned to each contact.
pub struct Init {
    /// The palm pose (object frame).
    pub palm_pose: Isometry3<f64>,
    /// Fingertip index for each contact.
    pub assignment: Vec<usize>,
    /// Soft intersection over union of the heatmap this pose predicts with the given one.
    pub iou: f64,
}

/// Best rigid transform taking `from[i]` onto `to[i]` (weights `w`), Kabsch.
pub(crate) fn kabsch(from: &[Point3<f64>], to: &[Point3<f64>], w: &[f64]) -> Isometry3<f64> {
    let total: f64 = w.iter().sum();
    let ca = from.iter().zip(w).map(|(p, wi)| p.coords * *wi).sum::<Vector3<f64>>() / total;
    let cb = to.iter().zip(w).map(|(p, wi)| p.coords * *wi).sum::<Vector3<f64>>() / total;
    let mut h = Matrix3::zeros();
    for ((a, b), wi) in from.iter().zip(to).zip(w) {
        h += (a.coords - ca) * (b.coords - cb).transpose() * *wi;
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = Rotation3::from_matrix_unchecked(vt.transpose() * d * u.transpose());
    let t = cb - r * ca;
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_rotation_matrix(&r))
}

/// Soft IoU of two heatmaps: sum of minima over sum of maxima.
pub(crate) fn soft_iou(a: &[f32], b: &[f32]) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        lo += x.min(*y) as f64;
        hi += x.max(*y) as f64;
    }
    if hi > 0.0 {
        lo / hi
    } else {
        0.0
    }
}

/// The palm pose that puts the rest-pose fingertips `assignment[k]` on contact `k` (points with
/// their inward normals), anchored behind the contacts: the palm origin sits as far from them
/// as the fingertips are from it at rest, opposite to the mean inward normal, its approach axis
/// pointing in, so one or two contacts still fix a pose.
pub fn fit(hand: &HandModel, contacts: &[Point3<f64>], normals: &[Vector3<f64>], assignment: &[usize]) -> Isometry3<f64> {
    let rest = hand.poses(&hand.rest);
    let mut from: Vec<Point3<f64>> = assignment.iter().map(|&t| hand.tip_position(&rest, t)).collect();
    let mut to: Vec<Point3<f64>> = contacts.iter().zip(normals).zip(assignment).map(|((p, n), &t)| p - n * hand.tips[t].radius).collect();
    let mut w = vec![1.0; from.len()];
    let mean_n = normals.iter().sum::<Vector3<f64>>().normalize();
    let centroid = Point3::from(from.iter().map(|p| p.coords).sum::<Vector3<f64>>() / from.len() as f64);
    let reach = centroid.coords.norm();
    let to_centroid = Point3::from(to.iter().map(|p| p.coords).sum::<Vector3<f64>>() / to.len() as f64);
    from.push(Point3::origin());
    to.push(to_centroid - mean_n * reach);
    w.push(0.5);
    from.push(Point3::from(hand.approach.into_inner() * reach));
    to.push(to_centroid);
    w.push(0.25);
    kabsch(&from, &to, &w)
}

/// The best-scoring palm pose over all assignments of fingertips to `contacts`.
pub fn initialize(
    hand: &HandModel,
    points: &[Point3<f64>],
    normals: &[Vector3<f64>],
    heat: &[f32],
    contacts: &[usize],
    sigma: f64,
) -> Option<Init> {
    if contacts.is_empty() || contacts.len() > hand.tips.len() {
        return None;
    }
    let rest = hand.poses(&hand.rest);
    let tips: Vec<Point3<f64>> = (0..hand.tips.len()).map(|t| hand.tip_position(&rest, t)).collect();
    let mut best: Option<Init> = None;
    let contact_points: Vec<Point3<f64>> = contacts.iter().map(|&i| points[i]).collect();
    let contact_normals: Vec<Vector3<f64>> = contacts.iter().map(|&i| normals[i]).collect();
    for assignment in super::seat::assignments(contacts.len(), hand.tips.len()) {
        let pose = fit(hand, &contact_points, &contact_normals, &assignment);
        let fitted: Vec<Point3<f64>> = assignment.iter().map(|&t| pose * tips[t]).collect();
        let predicted: Vec<f32> = points
            .iter()
            .map(|p| fitted.iter().map(|f| (-(p - f).norm_squared() / (2.0 * sigma * sigma)).exp()).fold(0.0, f64::max) as f32)
            .collect();
        let iou = soft_iou(&predicted, heat);
        if best.as_ref().is_none_or(|b| iou > b.iou) {
            best = Some(Init { palm_pose: pose, assignment, iou });
        }
    }
    best
}
