//! One object at one scale, prepared for label generation: exact signed distance to its
//! surface (parry's BVH with pseudo-normals), a grid over its cloud for nearest-point lookups,
//! and a k-nearest-neighbour graph over the cloud for geodesic distances.

use crate::articulated::Joint;
use crate::mesh::{TriMesh, Vec3};
use nalgebra::{Matrix3, Point3, Vector3};
use parry3d::math::Vector as PVec;
use parry3d::query::{PointQuery, Ray, RayCast};
use parry3d::shape::{TriMesh as PMesh, TriMeshFlags};

/// Why an object cannot be labelled.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SceneError {
    #[error("object mesh unusable for distance queries: {0}")]
    Mesh(String),
    #[error("empty object mesh")]
    Empty,
    #[error("no cloud point lies on the moving part")]
    NoPartPoints,
}

/// An object at one size as the label and refinement stages see it: its cloud, exact surface, mass properties and k-NN graph (object frame: centre of mass at the origin, metres).
pub struct Scene {
    /// Cloud points.
    pub points: Vec<Point3<f64>>,
    /// Unit normals pointing into the object.
    pub normals: Vec<Vector3<f64>>,
    /// Region of each cloud point.
    pub regions: Vec<u16>,
    /// Mass (kg).
    pub mass: f64,
    /// About the centre of mass, which is the origin of the object frame.
    pub inertia: Matrix3<f64>,
    /// Longest bounding-box edge of the cloud (m).
    pub extent: f64,
    surface: PMesh,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    grid: PointGrid,
    /// For each cloud point, its neighbours and the distances to them.
    pub graph: Vec<Vec<(u32, f64)>>,
    /// Articulated objects: the cloud points fingers may touch (those on the moving part).
    pub(crate) contactable: Option<Vec<usize>>,
    /// Articulated objects: the joint and the inertia it sees.
    pub joint: Option<(Joint, f64)>,
}

/// Neighbours per point in the cloud's k-NN graph.
pub const GRAPH_NEIGHBOURS: usize = 8;

impl Scene {
    /// The scene of a mesh and its cloud at this size, with its density's mass properties.
    pub fn new(
        mesh: &TriMesh,
        points: &[Vec3],
        normals: &[Vec3],
        regions: &[u16],
        mass: f64,
        inertia: [[f64; 3]; 3],
        grid_cell: f64,
    ) -> Result<Scene, SceneError> {
        let vertices: Vec<PVec> = mesh.vertices.iter().map(|v| PVec::new(v[0] as f32, v[1] as f32, v[2] as f32)).collect();
        let surface =
            PMesh::with_flags(vertices, mesh.faces.clone(), TriMeshFlags::ORIENTED).map_err(|e| SceneError::Mesh(format!("{e:?}")))?;
        let (lo, hi) = mesh.bounds().ok_or(SceneError::Empty)?;
        let points: Vec<Point3<f64>> = points.iter().map(|p| Point3::from(*p)).collect();
        let (clo, chi) =
            points.iter().fold((Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)), |(a, b), p| (a.inf(&p.coords), b.sup(&p.coords)));
        let extent = (chi - clo).max();
        let grid = PointGrid::new(&points, grid_cell);
        let graph = knn_graph(&points, GRAPH_NEIGHBOURS);
        Ok(Scene {
            normals: normals.iter().map(|n| Vector3::from(*n)).collect(),
            regions: regions.to_vec(),
            mass,
            inertia: Matrix3::from_fn(|r, c| inertia[r][c]),
            extent,
            surface,
            lo: Vector3::from(lo),
            hi: Vector3::from(hi),
            grid,
            graph,
            points,
            contactable: None,
            joint: None,
        })
    }

    /// Make this an articulated scene: only points with `part_ids[i] == 1` can be touched, and
    /// labels are projected on `joint` (which sees `inertia`).
    pub(crate) fn with_joint(mut self, part_ids: &[u8], joint: Joint, inertia: f64) -> Result<Scene, SceneError> {
        let ids: Vec<usize> = (0..part_ids.len()).filter(|&i| part_ids[i] == 1).collect();
        if ids.is_empty() {
            return Err(SceneError::NoPartPoints);
        }
        self.contactable = Some(ids);
        self.joint = Some((joint, inertia));
        Ok(self)
    }

    /// The cloud as the dense fields read it (rigid objects: every point moves).
    pub fn view(&self) -> super::CloudView<'_> {
        super::CloudView { points: &self.points, regions: &self.regions, graph: &self.graph, extent: self.extent, moving: None }
    }

    pub(crate) fn can_touch(&self, i: usize) -> bool {
        self.contactable.as_ref().is_none_or(|ids| ids.binary_search(&i).is_ok())
    }

    /// The surface's bounding box (object frame).
    pub(crate) fn aabb(&self) -> parry3d::bounding_volume::Aabb {
        self.surface.local_aabb()
    }

    /// Signed distance to the surface: negative inside the object.
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let q = PVec::new(p.x as f32, p.y as f32, p.z as f32);
        let proj = self.surface.project_local_point(q, false);
        let d = (proj.point - q).length() as f64;
        if proj.is_inside {
            -d
        } else {
            d
        }
    }

    /// The object's triangles whose bounding boxes meet `aabb` (object frame), as parry
    /// triangles with outward winding.
    pub(crate) fn triangles_in<'a>(
        &'a self,
        aabb: &'a parry3d::bounding_volume::Aabb,
    ) -> impl Iterator<Item = parry3d::shape::Triangle> + 'a {
        self.surface.bvh().intersect_aabb(aabb).map(|i| self.surface.triangle(i))
    }

    /// Where a ray from surface point `p` going into the object along `inward` leaves it.
    pub(crate) fn exit_point(&self, p: &Point3<f64>, inward: &Vector3<f64>) -> Option<Point3<f64>> {
        let d = inward.normalize();
        let start = p + d * 1e-6;
        let ray = Ray::new(PVec::new(start.x as f32, start.y as f32, start.z as f32), PVec::new(d.x as f32, d.y as f32, d.z as f32));
        let t = self.surface.cast_local_ray(&ray, (4.0 * self.extent) as f32, false)?;
        Some(start + d * t as f64)
    }

    /// Signed distance and the nearest surface point.
    pub(crate) fn closest(&self, p: &Point3<f64>) -> (f64, Point3<f64>) {
        let q = PVec::new(p.x as f32, p.y as f32, p.z as f32);
        let proj = self.surface.project_local_point(q, false);
        let c = Point3::new(proj.point.x as f64, proj.point.y as f64, proj.point.z as f64);
        let d = (c - p).norm();
        (if proj.is_inside { -d } else { d }, c)
    }

    /// Depth of the deepest of `points` inside the object (0 when none is inside). Points
    /// outside the bounding box by more than `margin` are skipped without a query.
    pub fn penetration(&self, points: impl Iterator<Item = Point3<f64>>, margin: f64) -> f64 {
        let mut deepest: f64 = 0.0;
        for p in points {
            let c = p.coords;
            if (0..3).any(|k| c[k] < self.lo[k] - margin || c[k] > self.hi[k] + margin) {
                continue;
            }
            deepest = deepest.max(-self.signed_distance(&p));
        }
        deepest
    }

    /// The cloud point nearest to `p` within the grid cell size, if any.
    pub(crate) fn nearest_point(&self, p: &Point3<f64>) -> Option<(usize, f64)> {
        self.grid.nearest(&self.points, p)
    }
}

/// Uniform grid over the cloud's bounding box (one cell of margin); lookups only search the
/// 27 cells around the query and give up at once for queries outside the box.
struct PointGrid {
    cell: f64,
    origin: Vector3<f64>,
    dims: [i64; 3],
    /// Point indices by cell, cells in x-fastest order: `start[c]..start[c + 1]` into `ids`.
    start: Vec<u32>,
    ids: Vec<u32>,
}

impl PointGrid {
    fn new(points: &[Point3<f64>], cell: f64) -> PointGrid {
        let (lo, hi) =
            points.iter().fold((Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)), |(a, b), p| (a.inf(&p.coords), b.sup(&p.coords)));
        let origin = lo - Vector3::repeat(cell);
        let dims = [0, 1, 2].map(|k| ((hi[k] - origin[k]) / cell).floor() as i64 + 2);
        let mut grid = PointGrid { cell, origin, dims, start: Vec::new(), ids: Vec::new() };
        let n_cells = (dims[0] * dims[1] * dims[2]) as usize;
        let mut counts = vec![0u32; n_cells + 1];
        let slots: Vec<usize> = points.iter().map(|p| grid.slot(grid.key(p)).expect("points lie inside their own grid")).collect();
        for &c in &slots {
            counts[c + 1] += 1;
        }
        for c in 0..n_cells {
            counts[c + 1] += counts[c];
        }
        let mut fill = counts.clone();
        let mut ids = vec![0u32; points.len()];
        for (i, &c) in slots.iter().enumerate() {
            ids[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid.start = counts;
        grid.ids = ids;
        grid
    }

    fn key(&self, p: &Point3<f64>) -> [i64; 3] {
        [0, 1, 2].map(|k| ((p[k] - self.origin[k]) / self.cell).floor() as i64)
    }

    fn slot(&self, k: [i64; 3]) -> Option<usize> {
        if (0..3).any(|i| k[i] < 0 || k[i] >= self.dims[i]) {
            return None;
        }
        Some((k[0] + self.dims[0] * (k[1] + self.dims[1] * k[2])) as usize)
    }

    fn nearest(&self, points: &[Point3<f64>], p: &Point3<f64>) -> Option<(usize, f64)> {
        let k = self.key(p);
        if (0..3).any(|i| k[i] < -1 || k[i] > self.dims[i]) {
            return None;
        }
        // How far `p` sits inside its own cell from the low and the high side, per axis: a
        // neighbour's box is that far away along the axis it lies on.
        let low: [f64; 3] = [0, 1, 2].map(|i| p[i] - (self.origin[i] + k[i] as f64 * self.cell));
        let high: [f64; 3] = [0, 1, 2].map(|i| self.cell - low[i]);
        let limit = self.cell * self.cell;
        // Squared distances; the home cell first, then only neighbours whose box can hold a
        // point at least as near as the best so far (and within one cell of `p`).
        let mut best: Option<(usize, f64)> = None;
        let visit = |c: usize, best: &mut Option<(usize, f64)>| {
            for &i in &self.ids[self.start[c] as usize..self.start[c + 1] as usize] {
                let d = (points[i as usize] - p).norm_squared();
                // Ties go to the lower index so results never depend on visiting order.
                if best.is_none_or(|(bi, bd)| d < bd || (d == bd && (i as usize) < bi)) {
                    *best = Some((i as usize, d));
                }
            }
        };
        if let Some(c) = self.slot(k) {
            visit(c, &mut best);
        }
        for dz in -1i64..=1 {
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    if (dx, dy, dz) == (0, 0, 0) {
                        continue;
                    }
                    let gap = |d: i64, i: usize| match d {
                        -1 => low[i] * low[i],
                        1 => high[i] * high[i],
                        _ => 0.0,
                    };
                    let box_distance = gap(dx, 0) + gap(dy, 1) + gap(dz, 2);
                    if box_distance > limit || best.is_some_and(|(_, bd)| box_distance > bd) {
                        continue;
                    }
                    let Some(c) = self.slot([k[0] + dx, k[1] + dy, k[2] + dz]) else { continue };
                    visit(c, &mut best);
                }
            }
        }
        best.filter(|&(_, d)| d <= limit).map(|(i, d)| (i, d.sqrt()))
    }
}

/// Symmetric k-nearest-neighbour graph (brute force; clouds are a few thousand points).
pub fn knn_graph(points: &[Point3<f64>], k: usize) -> Vec<Vec<(u32, f64)>> {
    let n = points.len();
    let mut graph: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
    for i in 0..n {
        let mut d: Vec<(f64, u32)> = (0..n).filter(|&j| j != i).map(|j| ((points[i] - points[j]).norm(), j as u32)).collect();
        let kk = k.min(d.len());
        if kk == 0 {
            continue;
        }
        d.select_nth_unstable_by(kk - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(dist, j) in &d[..kk] {
            graph[i].push((j, dist));
            graph[j as usize].push((i as u32, dist));
        }
    }
    for adj in &mut graph {
        adj.sort_by_key(|a| a.0);
        adj.dedup_by_key(|e| e.0);
    }
    graph
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedural::box_mesh;

    #[test]
    fn signed_distance_of_a_box() {
        let mesh = box_mesh([0.2, 0.2, 0.2]);
        let pts = vec![[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]];
        let nrm = vec![[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let scene = Scene::new(&mesh, &pts, &nrm, &[0, 0], 1.0, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], 0.05).unwrap();
        assert!((scene.signed_distance(&Point3::new(0.0, 0.0, 0.05)) + 0.05).abs() < 1e-6);
        assert!((scene.signed_distance(&Point3::new(0.0, 0.0, 0.15)) - 0.05).abs() < 1e-6);
        assert!((scene.signed_distance(&Point3::new(0.13, 0.0, 0.0)) - 0.03).abs() < 1e-6);
        let depth = scene.penetration([Point3::new(0.09, 0.0, 0.0), Point3::new(0.5, 0.0, 0.0)].into_iter(), 0.0);
        assert!((depth - 0.01).abs() < 1e-6, "{depth}");
    }
}
