//! Palm poses facing the object: back off from a surface point along its normal, turn the
//! palm's approach axis into the object with a bounded jitter, and roll it at random.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;

/// A unit vector within `max_angle` of `axis`, uniform over the spherical cap.
pub(crate) fn jitter(axis: &Unit<Vector3<f64>>, max_angle: f64, rng: &mut impl Rng) -> Unit<Vector3<f64>> {
    let cos_t = 1.0 - rng.random::<f64>() * (1.0 - max_angle.cos());
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi = rng.random::<f64>() * std::f64::consts::TAU;
    let (t1, t2) = super::forces::tangent_basis(axis);
    Unit::new_normalize(axis.into_inner() * cos_t + t1 * (sin_t * phi.cos()) + t2 * (sin_t * phi.sin()))
}

/// Palm frame in the object frame: its approach axis `approach` (palm frame) points along
/// `into` (object frame), rolled by `roll` about it, origin at `origin`.
pub(crate) fn facing(approach: &Unit<Vector3<f64>>, into: &Unit<Vector3<f64>>, roll: f64, origin: Point3<f64>) -> Isometry3<f64> {
    let align = UnitQuaternion::rotation_between_axis(approach, into).unwrap_or_else(|| {
        // Opposite vectors: any half turn about an axis perpendicular to `approach`.
        let (t1, _) = super::forces::tangent_basis(approach);
        UnitQuaternion::from_axis_angle(&Unit::new_normalize(t1), std::f64::consts::PI)
    });
    let rotation = UnitQuaternion::from_axis_angle(into, roll) * align;
    Isometry3::from_parts(Translation3::from(origin.coords), rotation)
}
