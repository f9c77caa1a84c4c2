//! Oriented surface point cloud: dense area-weighted samples, thinned by farthest point
//! sampling, each with the inward normal of the face it lies on. Optionally, samples where the
//! object is too thin along that normal (a fin, a sliver wall) are not taken, so that every
//! point's inward normal leads into the object.

use crate::deadline::{Deadline, TimedOut};
use crate::mesh::{add, normalized, scale, sub, TriMesh, Vec3};
use crate::seed;
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The surface cloud's settings (`[cloud]` in a recipe).
pub struct CloudParams {
    /// Points per cloud.
    pub points: usize,
    /// Dense samples per output point before farthest point sampling.
    pub oversampling: usize,
    /// k-means manipulation regions over the cloud.
    pub regions: usize,
    /// Every point moved this far (m, at each of the object's sizes) along its inward normal
    /// is inside the object: samples on thinner features are not taken (0: take all).
    pub inward_step_m: f64,
}

impl CloudParams {
    /// Checks every key; the error names it.
    pub fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::require;
        require((1..=1_000_000).contains(&self.points), "points", || format!("must be in 1..=1000000, got {}", self.points))?;
        require((1..=64).contains(&self.oversampling), "oversampling", || format!("must be in 1..=64, got {}", self.oversampling))?;
        require(self.regions >= 1 && self.regions <= self.points, "regions", || {
            format!("must be in 1..=points ({}), got {}", self.points, self.regions)
        })?;
        // A negative or NaN step would turn the inside guarantee off without saying so.
        require((0.0..=0.05).contains(&self.inward_step_m), "inward_step_m", || {
            format!("must be in [0, 0.05] m (0: off), got {}", self.inward_step_m)
        })
    }
}

impl Default for CloudParams {
    fn default() -> Self {
        Self { points: 2048, oversampling: 8, regions: 32, inward_step_m: 1e-3 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
/// An oriented point cloud.
pub struct PointCloud {
    /// Points.
    pub points: Vec<Vec3>,
    /// Unit normals pointing into the object.
    pub normals: Vec<Vec3>,
}

/// Samples `params.points` points without the inward-step filter.
pub fn sample(mesh: &TriMesh, params: &CloudParams, seed_value: u64) -> PointCloud {
    sample_with_faces(mesh, params, seed_value, &[], Deadline::none()).expect("no time limit").cloud
}

/// A sampled cloud, the face each point lies on, and where the inward step does not hold.
pub(crate) struct Sampled {
    pub cloud: PointCloud,
    pub faces: Vec<usize>,
    /// Per point: 1 where the point lies on a feature too thin for the inward step (or the mesh
    /// could not be queried), so its step is not vouched for. Empty when every step holds.
    pub thin: Vec<u8>,
}

/// How close (unit-box units, the longest edge being 1) every sample on a feature too thin
/// for the inward step must end up to a chosen point. Thin samples only compete with the
/// others while they are farther than this from every chosen point, so a fin or a rim keeps
/// points about this far apart while thick surface gets all the rest. 2048 points spread
/// evenly over a unit cube are about 3.4 % apart (hexagon circumradius), which this matches;
/// the coverage target is 5 % of the object's size.
pub(crate) const THIN_COVER: f64 = 0.03;

/// Like [`sample`], also giving the face each point lies on. With `inward_steps` (mesh units),
/// samples whose every step that far along their inward normal lands inside the mesh are
/// preferred: farthest point sampling takes a sample that fails a step only while it is more
/// than [`THIN_COVER`] from every point taken (or once the passing ones run out), and marks it
/// in `thin`. Thin walls, fins and rims are thus covered without the guarantee being claimed
/// for them; an object thin all over gets an ordinary cloud, every point marked.
pub(crate) fn sample_with_faces(
    mesh: &TriMesh,
    params: &CloudParams,
    seed_value: u64,
    inward_steps: &[f64],
    deadline: Deadline,
) -> Result<Sampled, TimedOut> {
    let mut rng = seed::rng(seed_value);
    let areas: Vec<f64> = (0..mesh.faces.len()).map(|f| mesh.face_area(f)).collect();
    let mut cumulative = Vec::with_capacity(areas.len());
    let mut total = 0.0;
    for a in &areas {
        total += a;
        cumulative.push(total);
    }
    let dense = params.points * params.oversampling.max(1);
    let mut points = Vec::with_capacity(dense);
    let mut faces = Vec::with_capacity(dense);
    for _ in 0..dense {
        let t = rng.random::<f64>() * total;
        let f = cumulative.partition_point(|&c| c < t).min(areas.len() - 1);
        let [a, b, c] = mesh.triangle(f);
        let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        points.push(add(a, add(scale(sub(b, a), u), scale(sub(c, a), v))));
        faces.push(f);
    }
    let inward = |f: usize| normalized(scale(mesh.face_cross(f), -1.0));
    let steps: Vec<f64> = inward_steps.iter().copied().filter(|s| *s > 0.0).collect();
    let passes = if steps.is_empty() {
        None
    } else {
        // A mesh that cannot be queried vouches for no step.
        let inside = steps_inside(mesh, &points, &faces, &inward, &steps, deadline).unwrap_or_else(|| vec![false; points.len()]);
        deadline.check()?;
        Some(inside)
    };
    let chosen = match &passes {
        Some(inside) => farthest_points_preferring(&points, params.points, inside, THIN_COVER),
        None => farthest_points(&points, params.points),
    };
    let thin = match &passes {
        Some(inside) if chosen.iter().any(|&i| !inside[i]) => chosen.iter().map(|&i| u8::from(!inside[i])).collect(),
        _ => Vec::new(),
    };
    let cloud =
        PointCloud { points: chosen.iter().map(|&i| points[i]).collect(), normals: chosen.iter().map(|&i| inward(faces[i])).collect() };
    Ok(Sampled { cloud, faces: chosen.iter().map(|&i| faces[i]).collect(), thin })
}

/// For each sample: is the point each of `steps` along its face's inward normal inside the
/// mesh? Inside means both: parry's exact distance with pseudo-normals says so, and the winding
/// number is above 1/2 (the definition readers check against). On a clean closed mesh the two
/// agree; where they do not (sub-cell slivers of a rebuilt soup, folds left by simplification)
/// the sample is not one a label should stand on. `None` when the mesh does not build.
/// Past `deadline` the remaining samples count as outside (the caller then gives up).
fn steps_inside(
    mesh: &TriMesh,
    points: &[Vec3],
    faces: &[usize],
    inward: &dyn Fn(usize) -> Vec3,
    steps: &[f64],
    deadline: Deadline,
) -> Option<Vec<bool>> {
    use parry3d::math::Vector as PVec;
    use parry3d::query::PointQuery;
    use parry3d::shape::{TriMesh as PMesh, TriMeshFlags};
    let vertices = mesh.vertices.iter().map(|v| PVec::new(v[0] as f32, v[1] as f32, v[2] as f32)).collect();
    let surface = PMesh::with_flags(vertices, mesh.faces.clone(), TriMeshFlags::ORIENTED).ok()?;
    let winding = crate::remesh::winding::WindingTree::new(mesh);
    Some(
        points
            .iter()
            .zip(faces)
            .map(|(p, &f)| {
                let n = inward(f);
                !deadline.passed()
                    && steps.iter().all(|&step| {
                        let q = add(*p, scale(n, step));
                        surface.project_local_point(PVec::new(q[0] as f32, q[1] as f32, q[2] as f32), false).is_inside
                            && winding.winding_number(q) > 0.5
                    })
            })
            .collect(),
    )
}

/// Greedy farthest point sampling starting from the first point; ties go to the lower index.
pub(crate) fn farthest_points(points: &[Vec3], count: usize) -> Vec<usize> {
    farthest_points_preferring(points, count, &vec![true; points.len()], 0.0)
}

/// Farthest point sampling that prefers the points marked in `preferred`: the others compete
/// only while they are farther than `cover` from every point taken, or once no preferred point
/// is left untaken. It starts from the first preferred point (the first point if none is);
/// ties go to the lower index. With every point preferred this is plain farthest point
/// sampling, and with every unpreferred point within `cover` of the result it is plain farthest
/// point sampling of the preferred points alone.
pub(crate) fn farthest_points_preferring(points: &[Vec3], count: usize, preferred: &[bool], cover: f64) -> Vec<usize> {
    let count = count.min(points.len());
    let cover2 = cover * cover;
    let mut chosen = Vec::with_capacity(count);
    let mut nearest = vec![f64::INFINITY; points.len()];
    let mut current = preferred.iter().position(|&p| p).unwrap_or(0);
    for _ in 0..count {
        chosen.push(current);
        let c = points[current];
        // The best candidate: (competes in the first rank, squared distance to the nearest
        // point taken), compared first rank first.
        let (mut best, mut best_first, mut best_d2) = (0, false, f64::NEG_INFINITY);
        for (i, p) in points.iter().enumerate() {
            let d = sub(*p, c);
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if d2 < nearest[i] {
                nearest[i] = d2;
            }
            // A point already taken (distance 0) never ranks first again.
            let first = nearest[i] > 0.0 && (preferred[i] || nearest[i] > cover2);
            if (first && !best_first) || (first == best_first && nearest[i] > best_d2) {
                (best, best_first, best_d2) = (i, first, nearest[i]);
            }
        }
        current = best;
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_on_features_too_thin_for_the_inward_step_are_marked() {
        let params = CloudParams { points: 256, oversampling: 4, regions: 4, inward_step_m: 0.0 };
        let cube = crate::procedural::box_mesh([1.0, 1.0, 1.0]);
        let plate = crate::procedural::box_mesh([1.0, 1.0, 0.01]);
        // A step of 2 % of the box fits the cube everywhere but the plate nowhere.
        assert!(sample_with_faces(&cube, &params, 1, &[0.02], Deadline::none()).unwrap().thin.is_empty());
        let sampled = sample_with_faces(&plate, &params, 1, &[0.02], Deadline::none()).unwrap();
        assert_eq!(sampled.cloud.points.len(), 256, "the thin plate still gets its cloud");
        // Its faces are too thin for the step, its rim (stepping sideways, into the plate) is not.
        for (n, thin) in sampled.cloud.normals.iter().zip(&sampled.thin) {
            assert_eq!(*thin, u8::from(n[2].abs() > 0.5), "normal {n:?}");
        }
        assert!(sampled.thin.iter().filter(|&&t| t == 1).count() > 200, "the faces are most of the plate");
        // No step asked for: nothing to mark.
        assert!(sample_with_faces(&plate, &params, 1, &[], Deadline::none()).unwrap().thin.is_empty());
    }

    #[test]
    fn preferring_nothing_or_everything_is_plain_farthest_point_sampling() {
        let mut rng = seed::rng(7);
        let points: Vec<Vec3> = (0..500).map(|_| [rng.random(), rng.random(), rng.random()]).collect();
        let plain = farthest_points(&points, 100);
        assert_eq!(farthest_points_preferring(&points, 100, &vec![false; 500], 0.05), plain);
        // Unpreferred points all within `cover` of the preferred ones' cloud change nothing.
        let preferred: Vec<bool> = (0..500).map(|i| i % 2 == 0).collect();
        let evens: Vec<Vec3> = points.iter().step_by(2).copied().collect();
        let of_evens: Vec<usize> = farthest_points(&evens, 100).into_iter().map(|i| 2 * i).collect();
        assert_eq!(farthest_points_preferring(&points, 100, &preferred, 10.0), of_evens);
    }
}
