//! Oriented surface point cloud: dense area-weighted samples, thinned by farthest point
//! sampling, each with the inward normal of the face it lies on.

use crate::mesh::{add, normalized, scale, sub, TriMesh, Vec3};
use crate::seed;
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CloudParams {
    pub points: usize,
    /// Dense samples per output point before farthest point sampling.
    pub oversampling: usize,
    /// k-means manipulation regions over the cloud.
    pub regions: usize,
}

impl Default for CloudParams {
    fn default() -> Self {
        Self { points: 2048, oversampling: 8, regions: 32 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointCloud {
    pub points: Vec<Vec3>,
    /// Unit normals pointing into the object.
    pub normals: Vec<Vec3>,
}

pub fn sample(mesh: &TriMesh, params: &CloudParams, seed_value: u64) -> PointCloud {
    sample_with_faces(mesh, params, seed_value).0
}

/// Like [`sample`], also giving the face each point lies on.
pub fn sample_with_faces(mesh: &TriMesh, params: &CloudParams, seed_value: u64) -> (PointCloud, Vec<usize>) {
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
    let chosen = farthest_points(&points, params.points);
    let cloud = PointCloud {
        points: chosen.iter().map(|&i| points[i]).collect(),
        normals: chosen.iter().map(|&i| normalized(scale(mesh.face_cross(faces[i]), -1.0))).collect(),
    };
    (cloud, chosen.iter().map(|&i| faces[i]).collect())
}

/// Greedy farthest point sampling starting from the first point; ties go to the lower index.
pub fn farthest_points(points: &[Vec3], count: usize) -> Vec<usize> {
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
