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
    sample_with_faces(mesh, params, seed_value, &[], Deadline::none()).expect("no time limit").0
}

/// Like [`sample`], also giving the face each point lies on. With `inward_steps` (mesh units),
/// only samples whose every step that far along their inward normal lands inside the mesh are
/// kept, unless fewer than `params.points` would remain (an object thin all over keeps all).
/// The third value says whether the inward-step filter held: `false` when the mesh is too thin
/// for it (fewer than `params.points` samples pass, or the mesh cannot be queried), and then
/// every sample is kept.
pub(crate) fn sample_with_faces(
    mesh: &TriMesh,
    params: &CloudParams,
    seed_value: u64,
    inward_steps: &[f64],
    deadline: Deadline,
) -> Result<(PointCloud, Vec<usize>, bool), TimedOut> {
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
    let mut held = steps.is_empty();
    if let Some(inside) = (!steps.is_empty()).then(|| steps_inside(mesh, &points, &faces, &inward, &steps, deadline)).flatten() {
        deadline.check()?;
        if inside.iter().filter(|&&i| i).count() >= params.points {
            let kept: Vec<usize> = (0..points.len()).filter(|&i| inside[i]).collect();
            points = kept.iter().map(|&i| points[i]).collect();
            faces = kept.iter().map(|&i| faces[i]).collect();
            held = true;
        }
    }
    let chosen = farthest_points(&points, params.points);
    let cloud =
        PointCloud { points: chosen.iter().map(|&i| points[i]).collect(), normals: chosen.iter().map(|&i| inward(faces[i])).collect() };
    Ok((cloud, chosen.iter().map(|&i| faces[i]).collect(), held))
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
    let count = count.min(points.len());
    let mut chosen = Vec::with_capacity(count);
    let mut nearest = vec![f64::INFINITY; points.len()];
    let mut current = 0;
    for _ in 0..count {
        chosen.push(current);
        let c = points[current];
        let mut best = (f64::NEG_INFINITY, 0);
        for (i, p) in points.iter().enumerate() {
            let d = sub(*p, c);
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if d2 < nearest[i] {
                nearest[i] = d2;
            }
            if nearest[i] > best.0 {
                best = (nearest[i], i);
            }
        }
        current = best.1;
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inward_step_filter_says_when_a_mesh_is_too_thin_for_it() {
        let params = CloudParams { points: 256, oversampling: 4, regions: 4, inward_step_m: 0.0 };
        let cube = crate::procedural::box_mesh([1.0, 1.0, 1.0]);
        let plate = crate::procedural::box_mesh([1.0, 1.0, 0.01]);
        // A step of 2 % of the box fits the cube everywhere but the plate nowhere.
        assert!(sample_with_faces(&cube, &params, 1, &[0.02], Deadline::none()).unwrap().2);
        let (cloud, _, held) = sample_with_faces(&plate, &params, 1, &[0.02], Deadline::none()).unwrap();
        assert!(!held);
        assert_eq!(cloud.points.len(), 256, "the thin plate still gets its cloud");
        // No step asked for: nothing to hold.
        assert!(sample_with_faces(&plate, &params, 1, &[], Deadline::none()).unwrap().2);
    }
}
