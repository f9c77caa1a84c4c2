//! Exact collision geometry of a hand: each link's URDF `<collision>` elements as parry shapes
//! (primitives exactly, meshes as their convex hulls), posed by our forward kinematics, and the
//! allowed-collision matrix that says which link pairs are never checked against each other.
//!
//! The matrix is computed the way MoveIt's setup assistant does it: links joined by one joint
//! (or rigidly, through fixed joints) are *adjacent*; pairs already touching at the rest pose
//! are *at rest*; pairs touching in nearly every random configuration are *always*; pairs that
//! never come near each other in many random configurations are *never*. Every other pair —
//! finger against finger, finger against palm, thumb against palm — is checked exactly.

use super::model::Kinematics;
use crate::seed;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::math::{Pose, Vector as PVec};
use parry3d::shape::SharedShape;
use rand::Rng;
use std::cell::OnceCell;

/// One URDF collision element, in its link's frame: what a shard stores to re-check labels.
#[derive(Clone, Debug, PartialEq)]
pub enum Solid {
    /// Full edge lengths along x, y, z.
    Box([f64; 3]),
    /// Radius.
    Sphere(f64),
    /// Along z, centred at the origin.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Length along z.
        length: f64,
    },
    /// Along z, `length` between the cap centres.
    Capsule {
        /// Radius.
        radius: f64,
        /// Distance between the cap centres.
        length: f64,
    },
    /// A mesh element (URDF scale applied). Link against link it is checked as its convex
    /// hull; against the object, points inside it are judged on the mesh itself when it is a
    /// closed, consistently oriented surface, else on the hull (which contains it).
    Mesh {
        /// Vertices in the element frame.
        vertices: Vec<[f64; 3]>,
        /// Triangles.
        faces: Vec<[u32; 3]>,
    },
}

/// A collision element placed on its link.
#[derive(Clone, Debug)]
pub struct Element {
    /// The link it belongs to.
    pub link: usize,
    /// Element frame in the link frame (the URDF `<origin>`).
    pub origin: Isometry3<f64>,
    /// Its exact shape.
    pub solid: Solid,
    /// Points on the element's surface (its mesh or tessellation's vertices and dense samples),
    /// in the element frame: what one element is probed with against another.
    pub probes: Vec<[f64; 3]>,
}

/// Why a link pair is not checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Allowed {
    /// The links are joined by a joint.
    Adjacent,
    /// The links overlap at the rest pose.
    AtRest,
    /// The links overlap in nearly every sampled configuration.
    Always,
    /// The links never come near each other in any sampled configuration.
    Never,
}

impl Allowed {
    /// The reason's name in shard attachments and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Allowed::Adjacent => "adjacent",
            Allowed::AtRest => "at_rest",
            Allowed::Always => "always",
            Allowed::Never => "never",
        }
    }
}

/// Random configurations used for the `always` and `never` entries (MoveIt uses 10,000; the
/// `never` rule here asks for a 5 mm gap between bounding spheres, which makes fewer safe).
const MATRIX_SAMPLES: usize = 2000;
/// A pair in contact in at least this share of the samples is `always` in contact.
const ALWAYS_SHARE: f64 = 0.95;
/// Every this many samples, pairs are also checked for exact overlap (the `always` rule).
const ALWAYS_EVERY: usize = 10;
/// A pair counts as `never` only if it stays at least this far apart in every sample (m).
const NEVER_GAP: f64 = 0.005;

/// How deep a point lies inside an element, exactly: a primitive's or closed mesh's own point
/// query, or a hull's face planes (inside a convex polyhedron the distance to its boundary is
/// the smallest distance to a face plane; parry's GJK on large hulls misjudges it).
#[derive(Clone)]
pub(crate) enum Inside {
    Planes(Vec<(Vector3<f64>, f64)>),
    Shape(SharedShape),
}

impl Inside {
    /// Depth of `q` (shape frame) inside, 0 outside, and the nearest boundary point (shape frame).
    pub fn depth(&self, q: &nalgebra::Point3<f64>) -> (f64, nalgebra::Point3<f64>) {
        self.depth_from(q, &mut 0)
    }

    /// [`depth`](Self::depth), trying the face plane `hint` first and leaving in it the plane a
    /// point was found outside of: neighbouring points of a run are mostly outside the same one.
    pub(crate) fn depth_from(&self, q: &nalgebra::Point3<f64>, hint: &mut usize) -> (f64, nalgebra::Point3<f64>) {
        match self {
            Inside::Planes(planes) => {
                if let Some((n, off)) = planes.get(*hint) {
                    if off - n.dot(&q.coords) <= 0.0 {
                        return (0.0, *q);
                    }
                }
                let (mut depth, mut normal) = (f64::INFINITY, Vector3::zeros());
                for (i, (n, off)) in planes.iter().enumerate() {
                    let d = off - n.dot(&q.coords);
                    // Outside one face plane is outside the hull: most probes stop here.
                    if d <= 0.0 {
                        *hint = i;
                        return (0.0, *q);
                    }
                    if d < depth {
                        depth = d;
                        normal = *n;
                    }
                }
                if depth > 0.0 {
                    (depth, q + normal * depth)
                } else {
                    (0.0, *q)
                }
            }
            Inside::Shape(shape) => {
                let proj = shape.project_local_point(PVec::new(q.x as f32, q.y as f32, q.z as f32), false);
                let b = nalgebra::Point3::new(proj.point.x as f64, proj.point.y as f64, proj.point.z as f64);
                (if proj.is_inside { (b - q).norm() } else { 0.0 }, b)
            }
        }
    }
}

/// One element as the hand-object judge sees it.
pub(crate) struct Solid3<'a> {
    /// Shape frame in the link frame.
    pub local: Isometry3<f64>,
    /// The convex shape (primitive or hull): bounds and support points.
    pub hull: &'a SharedShape,
    /// Inside test: a closed mesh's own surface, else the convex shape.
    pub inside: &'a Inside,
    /// The boundary `inside` judges, for projections onto it.
    pub surface: &'a SharedShape,
    /// Surface points (shape frame), about 1.5 mm apart, vertices included, grouped by cell.
    pub probes: &'a [PVec],
    /// The probes' cells: a query far from a cell's bounding sphere skips its probes.
    pub cells: &'a [ProbeCell],
}

/// A run of probes (`start..end` in the probe list) inside a sphere (shape frame).
#[derive(Clone, Debug)]
pub(crate) struct ProbeCell {
    pub centre: PVec,
    pub radius: f32,
    pub start: usize,
    pub end: usize,
}

/// Edge of the cubes probes are grouped by (m).
const PROBE_CELL: f32 = 0.006;

/// Sorts `probes` by cell and returns the cells.
fn group_probes(probes: &mut [PVec]) -> Vec<ProbeCell> {
    let key = |p: &PVec| ((p.x / PROBE_CELL).floor() as i64, (p.y / PROBE_CELL).floor() as i64, (p.z / PROBE_CELL).floor() as i64);
    probes.sort_by(|a, b| key(a).cmp(&key(b)).then(a.x.total_cmp(&b.x)).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
    let mut cells = Vec::new();
    let mut start = 0;
    while start < probes.len() {
        let k = key(&probes[start]);
        let end = start + probes[start..].iter().take_while(|p| key(p) == k).count();
        let run = &probes[start..end];
        let centre = run.iter().fold(PVec::ZERO, |acc, p| acc + *p) / run.len() as f32;
        let radius = run.iter().map(|p| (*p - centre).length()).fold(0.0, f32::max);
        cells.push(ProbeCell { centre, radius, start, end });
        start = end;
    }
    cells
}

struct Placed {
    link: usize,
    /// What point queries use link against link: the primitive (exact, closed form), or a
    /// mesh's hull as a closed triangle mesh (parry's GJK on large hulls misjudges distances).
    query: Inside,
    /// What object points are judged against: a closed mesh itself, else like `query`.
    inside: Inside,
    /// The boundary that `inside` judges, as a shape whose non-solid point projection lands on
    /// it (a primitive, a closed mesh, or a hull as a triangle mesh): hand-surface ascent
    /// moves along it.
    surface: SharedShape,
    /// `Element::probes` in the shape frame, for the other element's point queries; the hull's
    /// own vertices are among them.
    probes: Vec<PVec>,
    cells: Vec<ProbeCell>,
    /// Shape frame in the link frame (parry's cylinders run along y: turned onto z here).
    local: Isometry3<f64>,
    shape: SharedShape,
    /// Radius of a sphere around `local`'s origin holding the shape, for a cheap pre-test
    /// (shape frames only rotate the element frame, so it is the element's own bound).
    bound: f64,
    /// Separating-axis candidates of the convex shape (shape frame).
    axes: Axes,
}

/// What the separating-axis test needs of a convex shape: its face normals and its edges
/// (finitely many for hulls and boxes; a cylinder or capsule contributes its axis, a sphere
/// nothing, and curved parts are covered by the directions between the shapes).
#[derive(Clone, Default)]
struct Axes {
    normals: Vec<Vector3<f64>>,
    /// A sphere around each of a hull's faces (centre, radius; empty for primitives), to pass
    /// over faces far from where two shapes meet.
    face_spheres: Vec<(nalgebra::Point3<f64>, f64)>,
    /// A hull's vertices (empty for primitives, whose support map is used instead).
    vertices: Vec<Vector3<f64>>,
    /// Each hull vertex's neighbours along the hull's edges, for a support walk.
    neighbours: Vec<Vec<u32>>,
    /// Edge end points and unit direction.
    edges: Vec<(nalgebra::Point3<f64>, nalgebra::Point3<f64>, Vector3<f64>)>,
    /// A hull edge's two face normals, in the order of `edges` (empty for primitives): an
    /// edge pair is an axis candidate only where their arcs cross on the Gauss map.
    edge_faces: Vec<Option<[Vector3<f64>; 2]>>,
}

impl Axes {
    fn of(shape: &SharedShape) -> Axes {
        use nalgebra::Point3;
        let v = |p: PVec| Point3::new(p.x as f64, p.y as f64, p.z as f64);
        if let Some(poly) = shape.as_convex_polyhedron() {
            let pts = poly.points();
            let mut neighbours = vec![Vec::new(); pts.len()];
            for e in poly.edges() {
                let [a, b] = e.vertices;
                neighbours[a as usize].push(b);
                neighbours[b as usize].push(a);
            }
            let adjacent = poly.vertices_adj_to_face();
            let face_spheres = poly
                .faces()
                .iter()
                .map(|f| {
                    let first = f.first_vertex_or_edge as usize;
                    let corners: Vec<Point3<f64>> =
                        adjacent[first..first + f.num_vertices_or_edges as usize].iter().map(|&i| v(pts[i as usize])).collect();
                    let centre = Point3::from(corners.iter().map(|c| c.coords).sum::<Vector3<f64>>() / corners.len() as f64);
                    (centre, corners.iter().map(|c| (c - centre).norm()).fold(0.0, f64::max))
                })
                .collect();
            return Axes {
                normals: poly.faces().iter().map(|f| v(f.normal).coords).collect(),
                face_spheres,
                vertices: pts.iter().map(|p| v(*p).coords).collect(),
                neighbours,
                edges: poly
                    .edges()
                    .iter()
                    .map(|e| (v(pts[e.vertices[0] as usize]), v(pts[e.vertices[1] as usize]), v(e.dir).coords))
                    .collect(),
                // (parry leaves an edge's face as a triangle id when that triangle found no face.)
                edge_faces: poly
                    .edges()
                    .iter()
                    .map(|e| {
                        let [f, g] = e.faces.map(|f| poly.faces().get(f as usize).map(|f| v(f.normal).coords));
                        f.zip(g).map(|(f, g)| [f, g])
                    })
                    .collect(),
            };
        }
        if let Some(cuboid) = shape.as_cuboid() {
            let h = Vector3::new(cuboid.half_extents.x as f64, cuboid.half_extents.y as f64, cuboid.half_extents.z as f64);
            let mut edges = Vec::new();
            for k in 0..3 {
                let (i, j) = ((k + 1) % 3, (k + 2) % 3);
                for (si, sj) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                    let mut a = Vector3::zeros();
                    a[i] = si * h[i];
                    a[j] = sj * h[j];
                    let mut b = a;
                    a[k] = -h[k];
                    b[k] = h[k];
                    edges.push((Point3::from(a), Point3::from(b), Vector3::ith(k, 1.0)));
                }
            }
            return Axes { normals: vec![Vector3::x(), Vector3::y(), Vector3::z()], edges, ..Axes::default() };
        }
        if let Some(c) = shape.as_cylinder() {
            let h = c.half_height as f64;
            return Axes {
                normals: vec![Vector3::y()],
                edges: vec![(Point3::new(0.0, -h, 0.0), Point3::new(0.0, h, 0.0), Vector3::y())],
                ..Axes::default()
            };
        }
        if let Some(c) = shape.as_capsule() {
            let (a, b) = (v(c.segment.a), v(c.segment.b));
            return Axes { edges: (b - a).try_normalize(1e-12).map(|d| vec![(a, b, d)]).unwrap_or_default(), ..Axes::default() };
        }
        Axes::default()
    }
}

/// Exact link geometry plus the allowed-collision matrix.
pub struct LinkCollision {
    /// Every collision element, as built.
    pub elements: Vec<Element>,
    placed: Vec<Placed>,
    /// Per link, indices into `placed`.
    by_link: Vec<Vec<usize>>,
    /// Link pairs (a < b, both with geometry) that are checked.
    pub checked: Vec<(usize, usize)>,
    /// Link pairs (a < b) that are not, with the reason.
    pub allowed: Vec<(usize, usize, Allowed)>,
}

impl std::fmt::Debug for LinkCollision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LinkCollision({} elements, {} checked pairs, {} allowed)", self.elements.len(), self.checked.len(), self.allowed.len())
    }
}

impl Clone for LinkCollision {
    fn clone(&self) -> Self {
        LinkCollision {
            elements: self.elements.clone(),
            placed: self
                .placed
                .iter()
                .map(|p| Placed {
                    link: p.link,
                    query: p.query.clone(),
                    inside: p.inside.clone(),
                    surface: p.surface.clone(),
                    probes: p.probes.clone(),
                    cells: p.cells.clone(),
                    local: p.local,
                    shape: p.shape.clone(),
                    bound: p.bound,
                    axes: p.axes.clone(),
                })
                .collect(),
            by_link: self.by_link.clone(),
            checked: self.checked.clone(),
            allowed: self.allowed.clone(),
        }
    }
}

pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        PVec::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A collision element that cannot be an exact shape.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Debug, thiserror::Error)]
pub enum CollisionError {
    /// A mesh element whose points span no volume.
    #[error("collision element {element} of link `{link}`: its mesh has no 3D convex hull (flat or degenerate)")]
    NoHull { element: usize, link: String },
}

/// The parry shape of a solid, the frame it sits in (the solid's frame to the shape's) and the
/// radius of a sphere about the solid's origin holding it; `None` for a mesh without a hull.
fn shape_of(solid: &Solid) -> Option<(SharedShape, Isometry3<f64>, f64)> {
    let y_to_z =
        Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2));
    Some(match solid {
        Solid::Box(s) => (
            SharedShape::cuboid(s[0] as f32 / 2.0, s[1] as f32 / 2.0, s[2] as f32 / 2.0),
            Isometry3::identity(),
            0.5 * Vector3::from(*s).norm(),
        ),
        Solid::Sphere(r) => (SharedShape::ball(*r as f32), Isometry3::identity(), *r),
        Solid::Cylinder { radius, length } => {
            (SharedShape::cylinder(*length as f32 / 2.0, *radius as f32), y_to_z, radius.hypot(length / 2.0))
        }
        Solid::Capsule { radius, length } => {
            (SharedShape::capsule_z(*length as f32 / 2.0, *radius as f32), Isometry3::identity(), radius + length / 2.0)
        }
        Solid::Mesh { vertices: v, .. } => {
            let pts: Vec<PVec> = v.iter().map(|p| PVec::new(p[0] as f32, p[1] as f32, p[2] as f32)).collect();
            let shape = SharedShape::convex_hull(&pts)?;
            let bound = v.iter().map(|p| Vector3::from(*p).norm()).fold(0.0, f64::max);
            (shape, Isometry3::identity(), bound)
        }
    })
}

/// Is this a closed surface on which every edge is shared by exactly two faces in opposite
/// directions (so inside and outside are well defined)?
fn closed_and_oriented(faces: &[[u32; 3]]) -> bool {
    let mut directed = std::collections::HashMap::new();
    for f in faces {
        for k in 0..3 {
            *directed.entry((f[k], f[(k + 1) % 3])).or_insert(0u32) += 1;
        }
    }
    !faces.is_empty() && directed.iter().all(|(&(a, b), &n)| n == 1 && directed.get(&(b, a)) == Some(&1))
}

/// The mesh itself as a parry shape for inside tests, when it is closed and oriented.
fn solid_mesh(solid: &Solid) -> Option<SharedShape> {
    let Solid::Mesh { vertices, faces } = solid else { return None };
    if !closed_and_oriented(faces) {
        return None;
    }
    let v: Vec<PVec> = vertices.iter().map(|p| PVec::new(p[0] as f32, p[1] as f32, p[2] as f32)).collect();
    parry3d::shape::TriMesh::with_flags(v, faces.clone(), parry3d::shape::TriMeshFlags::ORIENTED).ok().map(SharedShape::new)
}

impl LinkCollision {
    /// Builds the exact shapes and the allowed-collision matrix. `rest` is the rest pose;
    /// `seed_value` draws the random configurations of the matrix.
    pub fn new(kin: &Kinematics, elements: Vec<Element>, rest: &[f64], seed_value: u64) -> Result<LinkCollision, CollisionError> {
        let mut placed = Vec::new();
        let mut by_link = vec![Vec::new(); kin.links.len()];
        for (i, e) in elements.iter().enumerate() {
            let (shape, frame, bound) =
                shape_of(&e.solid).ok_or_else(|| CollisionError::NoHull { element: i, link: kin.links[e.link].name.clone() })?;
            by_link[e.link].push(placed.len());
            let to_shape = frame.inverse();
            let mut probes: Vec<PVec> = e
                .probes
                .iter()
                .map(|p| {
                    let q = to_shape * nalgebra::Point3::from(*p);
                    PVec::new(q.x as f32, q.y as f32, q.z as f32)
                })
                .collect();
            let mut hull_surface = None;
            let query = match shape.as_convex_polyhedron() {
                Some(poly) => {
                    let (v, f) = poly.to_trimesh();
                    probes.extend(v.iter().copied());
                    hull_surface = parry3d::shape::TriMesh::new(v, f).ok().map(SharedShape::new);
                    // The hull's own faces (normal and a vertex each): triangulated slivers
                    // would give planes with arbitrary normals.
                    let pts = poly.points();
                    let planes = poly
                        .faces()
                        .iter()
                        .map(|f| {
                            let n = Vector3::new(f.normal.x as f64, f.normal.y as f64, f.normal.z as f64);
                            let p = pts[poly.vertices_adj_to_face()[f.first_vertex_or_edge as usize] as usize];
                            (n, n.dot(&Vector3::new(p.x as f64, p.y as f64, p.z as f64)))
                        })
                        .collect();
                    Inside::Planes(planes)
                }
                None => Inside::Shape(shape.clone()),
            };
            let closed = solid_mesh(&e.solid);
            let surface = closed.clone().or(hull_surface).unwrap_or_else(|| shape.clone());
            let inside = closed.map(Inside::Shape).unwrap_or_else(|| query.clone());
            let axes = Axes::of(&shape);
            let cells = group_probes(&mut probes);
            placed.push(Placed { link: e.link, query, inside, surface, probes, cells, local: e.origin * frame, shape, bound, axes });
        }
        let mut lc = LinkCollision { elements, placed, by_link, checked: Vec::new(), allowed: Vec::new() };
        lc.build_matrix(kin, rest, seed_value);
        Ok(lc)
    }

    fn build_matrix(&mut self, kin: &Kinematics, rest: &[f64], seed_value: u64) {
        let body = rigid_bodies(kin);
        let adjacent = |a: usize, b: usize| {
            body[a] == body[b]
                || kin.joints.iter().any(|j| {
                    j.kind != super::model::JointKind::Fixed
                        && ((body[j.parent] == body[a] && body[j.child] == body[b])
                            || (body[j.parent] == body[b] && body[j.child] == body[a]))
                })
        };
        let links: Vec<usize> = (0..kin.links.len()).filter(|&l| !self.by_link[l].is_empty()).collect();
        let mut candidates = Vec::new();
        for (i, &a) in links.iter().enumerate() {
            for &b in &links[i + 1..] {
                if adjacent(a, b) {
                    self.allowed.push((a, b, Allowed::Adjacent));
                } else {
                    candidates.push((a, b));
                }
            }
        }
        let rest_poses = kin.link_poses(rest);
        let mut open = Vec::new();
        for (a, b) in candidates {
            if self.pair_overlaps(&rest_poses, a, b) {
                self.allowed.push((a, b, Allowed::AtRest));
            } else {
                open.push((a, b));
            }
        }
        let mut rng = seed::rng(seed::derive(seed_value, &["allowed-collision matrix"]));
        // `never` is decided on bounding spheres (a pair whose spheres never come within 5 mm
        // cannot meet: conservative and cheap); `always` on exact overlap, every tenth sample.
        let mut touching = vec![0usize; open.len()];
        let mut near = vec![false; open.len()];
        let mut q = rest.to_vec();
        for sample in 0..MATRIX_SAMPLES {
            for (x, v) in q.iter_mut().zip(&kin.variables) {
                *x = if v.upper > v.lower { rng.random_range(v.lower..=v.upper) } else { v.lower };
            }
            let poses = kin.link_poses(&q);
            for (k, &(a, b)) in open.iter().enumerate() {
                let sphere_gap = self.sphere_gap(&poses, a, b);
                if sphere_gap < NEVER_GAP {
                    near[k] = true;
                }
                if sample % ALWAYS_EVERY == 0 && sphere_gap < 0.0 && self.pair_overlaps(&poses, a, b) {
                    touching[k] += 1;
                }
            }
        }
        for (k, &(a, b)) in open.iter().enumerate() {
            if touching[k] as f64 >= ALWAYS_SHARE * MATRIX_SAMPLES.div_ceil(ALWAYS_EVERY) as f64 {
                self.allowed.push((a, b, Allowed::Always));
            } else if !near[k] {
                self.allowed.push((a, b, Allowed::Never));
            } else {
                self.checked.push((a, b));
            }
        }
        self.allowed.sort_by_key(|&(a, b, _)| (a, b));
    }

    /// What the object is judged against, per element of `link`: see [`Solid3`].
    pub(crate) fn solids_of(&self, link: usize) -> impl Iterator<Item = Solid3<'_>> + '_ {
        self.by_link[link].iter().map(|&i| {
            let p = &self.placed[i];
            Solid3 { local: p.local, hull: &p.shape, inside: &p.inside, surface: &p.surface, probes: &p.probes, cells: &p.cells }
        })
    }

    fn world(&self, poses: &[Isometry3<f64>], p: &Placed) -> Isometry3<f64> {
        poses[p.link] * p.local
    }

    /// Smallest gap between the bounding spheres of the elements of links `a` and `b` (m).
    fn sphere_gap(&self, poses: &[Isometry3<f64>], a: usize, b: usize) -> f64 {
        let mut gap = f64::INFINITY;
        for &i in &self.by_link[a] {
            let pa = &self.placed[i];
            for &j in &self.by_link[b] {
                let pb = &self.placed[j];
                let centres = (self.world(poses, pa).translation.vector - self.world(poses, pb).translation.vector).norm();
                gap = gap.min(centres - pa.bound - pb.bound);
            }
        }
        gap
    }

    /// How deep links `a` and `b` overlap at these link poses (m; 0 when apart).
    pub fn pair_depth(&self, poses: &[Isometry3<f64>], a: usize, b: usize) -> f64 {
        self.pair_depth_above(poses, &self.boxes(), a, b, 0.0)
    }

    /// One empty box slot per element: [`pair_depth_above`](Self::pair_depth_above) fills
    /// each at most once per set of poses (a hull's box walks all its vertices, and an
    /// element takes part in many pairs).
    fn boxes(&self) -> Vec<OnceCell<Aabb>> {
        (0..self.placed.len()).map(|_| OnceCell::new()).collect()
    }

    /// Do links `a` and `b` overlap at all? (The matrix's rules need no depth.)
    fn pair_overlaps(&self, poses: &[Isometry3<f64>], a: usize, b: usize) -> bool {
        self.pair_depth_above(poses, &self.boxes(), a, b, f64::MIN_POSITIVE) > 0.0
    }

    /// Like [`pair_depth`](Self::pair_depth), but any value at or below `enough` may stand for
    /// all of them: a test against a tolerance stops as soon as the answer is known.
    /// `boxes`: the elements' boxes at `poses`, filled as needed.
    fn pair_depth_above(&self, poses: &[Isometry3<f64>], boxes: &[OnceCell<Aabb>], a: usize, b: usize, enough: f64) -> f64 {
        let box_of = |i: usize, w: &Isometry3<f64>| *boxes[i].get_or_init(|| self.placed[i].shape.compute_aabb(&to_pose(w)));
        let mut depth: f64 = 0.0;
        for &i in &self.by_link[a] {
            let pa = &self.placed[i];
            let wa = self.world(poses, pa);
            for &j in &self.by_link[b] {
                let pb = &self.placed[j];
                let wb = self.world(poses, pb);
                // Bounding spheres apart: no probe can be inside.
                if (wa.translation.vector - wb.translation.vector).norm() > pa.bound + pb.bound {
                    continue;
                }
                let boxes = (box_of(i, &wa), box_of(j, &wb));
                if !boxes.0.intersects(&boxes.1) {
                    continue;
                }
                let pair = PosedPair { wa, a: pa, wb, b: pb, boxes };
                let (deepest_point, towards) = probe_depth(&pair, enough.max(depth));
                // A point of one deep inside the other bounds the overlap from below; how far
                // one must move to separate them (what an independent checker's penetration
                // depth measures) can be twice that for crossing bars, so the judge is the
                // separating-axis bound, exact for polyhedra and never below the true value.
                if enough > 0.0 && deepest_point > enough {
                    // Over the tolerance already: that is all a tolerance test needs.
                    depth = depth.max(deepest_point);
                } else if deepest_point > 0.0 || !matrix_rule(enough) {
                    // The separating-axis test runs even when no probe is inside: two hull
                    // edges can cross by more than the tolerance between probes (a leap_hand
                    // pip against a neighbour's dip, 1.3 mm).
                    depth = depth.max(separation_depth(&pair, towards, enough.max(depth)));
                }
            }
        }
        depth
    }

    /// The deepest overlap among checked pairs with at least one link in `moving` (all pairs
    /// when `moving` is `None`): (link a, link b, depth in m), or `None` when nothing overlaps.
    pub fn deepest(&self, poses: &[Isometry3<f64>], moving: Option<&[bool]>) -> Option<(usize, usize, f64)> {
        let mut worst: Option<(usize, usize, f64)> = None;
        let boxes = self.boxes();
        for &(a, b) in &self.checked {
            if let Some(m) = moving {
                if !m[a] && !m[b] {
                    continue;
                }
            }
            let d = self.pair_depth_above(poses, &boxes, a, b, 0.0);
            if d > 0.0 && worst.is_none_or(|w| d > w.2) {
                worst = Some((a, b, d));
            }
        }
        worst
    }

    /// Does a checked pair (with a link in `moving`, if given) overlap by more than `tol`?
    pub(crate) fn collides(&self, poses: &[Isometry3<f64>], moving: Option<&[bool]>, tol: f64) -> bool {
        let boxes = self.boxes();
        self.checked.iter().any(|&(a, b)| moving.is_none_or(|m| m[a] || m[b]) && self.pair_depth_above(poses, &boxes, a, b, tol) > tol)
    }

    /// Link pairs that overlap at `poses` by more than `tol`, allowed ones included except the
    /// adjacent: what `contactforge hand` warns about at rest.
    pub(crate) fn overlapping_non_adjacent(&self, poses: &[Isometry3<f64>], tol: f64) -> Vec<(usize, usize, f64)> {
        let mut out = Vec::new();
        let pairs = self.checked.iter().copied().chain(self.allowed.iter().filter(|p| p.2 != Allowed::Adjacent).map(|p| (p.0, p.1)));
        for (a, b) in pairs {
            let d = self.pair_depth(poses, a, b);
            if d > tol {
                out.push((a, b, d));
            }
        }
        out.sort_by_key(|&(a, b, _)| (a, b));
        out
    }
}

/// Is this `pair_depth_above` bound the allowed-collision matrix's question "any overlap at
/// all?" (the smallest positive number)? Its rules stay on probes: near-touching curved
/// primitives can leave the separating-axis bound a hair above 0, which would allow a pair
/// that must be checked.
fn matrix_rule(enough: f64) -> bool {
    enough > 0.0 && enough < 1e-9
}

/// Two placed elements at their world poses, with their boxes there.
struct PosedPair<'a> {
    wa: Isometry3<f64>,
    a: &'a Placed,
    wb: Isometry3<f64>,
    b: &'a Placed,
    boxes: (Aabb, Aabb),
}

/// Deepest probe of either element inside the other (0 when none is). Point queries are exact
/// (closed forms for primitives, face planes for hulls, a closed mesh's own surface), so the
/// depth is exact up to the probe spacing. Stops at the first probe deeper than `enough`.
/// `boxes`: the two shapes' boxes at these poses.
fn probe_depth(pair: &PosedPair, enough: f64) -> (f64, Option<Vector3<f64>>) {
    let PosedPair { wa, a, wb, b, boxes } = pair;
    let (pa, pb) = (to_pose(wa), to_pose(wb));
    let (box_a, box_b) = boxes;
    let mut deepest = (0.0f64, None);
    for (from, pose_from, to, w_to, box_to) in [(a, &pa, b, wb, box_b), (b, &pb, a, wa, box_a)] {
        let into = w_to.inverse();
        let mut hint = 0;
        // A cell of probes whose sphere misses the other shape's box holds no probe inside it.
        let cells = from.cells.iter().filter(|c| {
            let centre = *pose_from * c.centre;
            (centre - centre.clamp(box_to.mins, box_to.maxs)).length() <= c.radius + 1e-6
        });
        for p in cells.flat_map(|c| &from.probes[c.start..c.end]) {
            let q = pose_from * *p;
            if box_to.contains_local_point(q) {
                let local = into * nalgebra::Point3::new(q.x as f64, q.y as f64, q.z as f64);
                let (d, boundary) = to.query.depth_from(&local, &mut hint);
                if d > deepest.0 {
                    deepest = (d, (w_to.rotation * (boundary - local)).try_normalize(1e-12));
                }
                if enough > 0.0 && deepest.0 > enough {
                    return deepest;
                }
            }
        }
    }
    deepest
}

/// The extent `(min, max)` of `d·x` over a placed shape at world pose `w` (world direction).
/// A hull's extremes are found by walking its edges uphill from `warm` (the vertices found for
/// the previous direction, updated): a vertex with no higher neighbour is the maximum of a
/// linear function over a convex polytope, and nearby directions need a few steps only.
fn extent(w: &Isometry3<f64>, p: &Placed, d: &Vector3<f64>, warm: &mut [usize; 2]) -> (f64, f64) {
    let local = w.rotation.inverse() * d;
    let offset = d.dot(&w.translation.vector);
    if !p.axes.vertices.is_empty() {
        warm[0] = climb(&p.axes, &-local, warm[0]);
        warm[1] = climb(&p.axes, &local, warm[1]);
        return (local.dot(&p.axes.vertices[warm[0]]) + offset, local.dot(&p.axes.vertices[warm[1]]) + offset);
    }
    let support = p.shape.as_support_map().expect("link shapes are convex");
    let at = |dir: Vector3<f64>| {
        let s = support.local_support_point(PVec::new(dir.x as f32, dir.y as f32, dir.z as f32));
        local.dot(&Vector3::new(s.x as f64, s.y as f64, s.z as f64))
    };
    (at(-local) + offset, at(local) + offset)
}

/// The hull vertex farthest along `d`, walking uphill along edges from vertex `from`.
fn climb(axes: &Axes, d: &Vector3<f64>, from: usize) -> usize {
    let mut at = from;
    let mut height = d.dot(&axes.vertices[at]);
    loop {
        let mut next = at;
        for &n in &axes.neighbours[at] {
            let h = d.dot(&axes.vertices[n as usize]);
            if h > height {
                (next, height) = (n as usize, h);
            }
        }
        if next == at {
            return at;
        }
        at = next;
    }
}

/// The smallest translation that separates two overlapping convex shapes, bounded from above
/// by the separating-axis test: the least overlap of their projections over the candidate
/// axes (both shapes' face normals, the direction between their centres, and cross products
/// of their edges that reach into the region where both boxes meet). With every edge pair this
/// is the exact penetration depth of two polyhedra; with fewer axes it can only be larger.
/// 0 when an axis separates; once an axis shows an overlap of at most `enough`, that overlap
/// is returned at once.
fn separation_depth(pair: &PosedPair, hint: Option<Vector3<f64>>, enough: f64) -> f64 {
    let PosedPair { wa, a, wb, b, boxes } = pair;
    let (box_a, box_b) = boxes;
    let Some(both) = box_a.intersection(box_b) else { return 0.0 };
    // The shapes' overlap along a coordinate axis is at most their boxes' overlap there, and
    // every direction bounds the depth from above: the boxes' thinnest overlap is a bound too.
    let thinnest = (both.maxs - both.mins).min_element() as f64;
    if thinnest <= enough {
        return thinnest.max(0.0);
    }
    // Under a tolerance, only the faces and edges that reach where the boxes meet, loosened by
    // it: the witness features of an axis whose overlap `o` is at most `enough` hold points of
    // the two shapes `o` apart, each in its own box, so both lie within `o` of the boxes'
    // intersection and no such axis is lost. The exact value (`enough` 0) uses every one.
    let region = (enough > 0.0).then(|| both.loosened((enough + 1e-4) as f32));
    let reaches = |centre: PVec, radius: f32| region.is_none_or(|r| (centre - centre.clamp(r.mins, r.maxs)).length() <= radius);
    let f32v = |q: nalgebra::Point3<f64>| PVec::new(q.x as f32, q.y as f32, q.z as f32);
    type NearEdge = (Vector3<f64>, Option<[Vector3<f64>; 2]>);
    let near = |w: &Isometry3<f64>, p: &Placed| -> Vec<NearEdge> {
        let hull = !p.axes.vertices.is_empty();
        p.axes
            .edges
            .iter()
            .enumerate()
            // A primitive's axis always (a cylinder's side against another's crosses them).
            .filter(|(_, (s, e, _))| {
                let (s, e) = (f32v(w * s), f32v(w * e));
                !hull || reaches((s + e) * 0.5, (e - s).length() * 0.5)
            })
            .map(|(i, (_, _, d))| (w.rotation * d, p.axes.edge_faces.get(i).copied().flatten().map(|n| n.map(|n| w.rotation * n))))
            .collect()
    };
    let between = box_b.center() - box_a.center();
    let centres = Vector3::new(between.x as f64, between.y as f64, between.z as f64).try_normalize(1e-12);
    // Two hull edges give a face of the shapes' Minkowski difference (the only cross products
    // that can be the least overlap) only where their arcs cross on the Gauss map. Built only
    // when the cheaper axes have not settled the question.
    let crossed = || -> Vec<Vector3<f64>> {
        let (edges_a, edges_b) = (near(wa, a), near(wb, b));
        let mut axes = Vec::new();
        for (ea, fa) in &edges_a {
            for (eb, fb) in &edges_b {
                let face = match (fa, fb) {
                    (Some([a1, a2]), Some([b1, b2])) => arcs_cross(a1, a2, &-b1, &-b2),
                    _ => true,
                };
                if face {
                    axes.extend(ea.cross(eb).try_normalize(1e-9));
                }
            }
        }
        axes
    };
    let (mut warm_a, mut warm_b) = ([0; 2], [0; 2]);
    let mut overlap = |d: &Vector3<f64>| {
        let ((a_lo, a_hi), (b_lo, b_hi)) = (extent(wa, a, d, &mut warm_a), extent(wb, b, d, &mut warm_b));
        (a_hi - b_lo).min(b_hi - a_lo)
    };
    let mut best = (f64::INFINITY, Vector3::z());
    let axes = hint
        .into_iter()
        .chain(centres)
        .chain(face_axes(wa, a, &reaches))
        .chain(face_axes(wb, b, &reaches))
        .chain(std::iter::once_with(crossed).flatten());
    for d in axes {
        let o = overlap(&d);
        if o <= 0.0 {
            return 0.0;
        }
        if o < best.0 {
            best = (o, d);
        }
        if best.0 <= enough {
            return best.0;
        }
    }
    // Curved surfaces have no finite axis set: walk the direction downhill from the best axis
    // (a pattern search on the sphere, the angle halving when no neighbour is better). Every
    // direction bounds the depth from above, so this only tightens the bound.
    let (mut least, mut d) = best;
    let mut angle: f64 = 0.2;
    for _ in 0..200 {
        if angle < 1e-3 {
            break;
        }
        let u = d.cross(&if d.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }).normalize();
        let v = d.cross(&u);
        let mut moved = false;
        for side in [u, -u, v, -v] {
            let next = (d * angle.cos() + side * angle.sin()).normalize();
            let o = overlap(&next);
            if o <= 0.0 {
                return 0.0;
            }
            if o < least {
                (least, d, moved) = (o, next, true);
                break;
            }
        }
        if least <= enough {
            return least;
        }
        if !moved {
            angle *= 0.5;
        }
    }
    least
}

/// A placed shape's face normals (world) whose faces reach where `reaches` says.
fn face_axes<'a>(w: &'a Isometry3<f64>, p: &'a Placed, reaches: &'a impl Fn(PVec, f32) -> bool) -> impl Iterator<Item = Vector3<f64>> + 'a {
    p.axes
        .normals
        .iter()
        .enumerate()
        .filter(move |&(i, _)| {
            p.axes.face_spheres.get(i).is_none_or(|(c, r)| {
                let c = w * c;
                reaches(PVec::new(c.x as f32, c.y as f32, c.z as f32), *r as f32)
            })
        })
        .map(move |(_, n)| w.rotation * n)
}

/// Do the arcs `a`-`b` and `c`-`d` (each less than half a great circle) cross on the unit
/// sphere? The edge-pair test of the separating-axis theorem on the Gauss map.
fn arcs_cross(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>) -> bool {
    let (b_x_a, d_x_c) = (b.cross(a), d.cross(c));
    let (cba, dba) = (c.dot(&b_x_a), d.dot(&b_x_a));
    let (adc, bdc) = (a.dot(&d_x_c), b.dot(&d_x_c));
    cba * dba < 0.0 && adc * bdc < 0.0 && cba * bdc > 0.0
}

/// Links joined by fixed joints move as one body: each link's body id (its topmost link
/// reached through fixed joints only).
fn rigid_bodies(kin: &Kinematics) -> Vec<usize> {
    let mut body: Vec<usize> = (0..kin.links.len()).collect();
    // Joints come parent-before-child, so a parent's body is final when its child is reached.
    for j in &kin.joints {
        if j.kind == super::model::JointKind::Fixed {
            body[j.child] = body[j.parent];
        }
    }
    body
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    /// A hull of random points on an ellipsoid, as the separating-axis test sees it.
    fn random_hull(rng: &mut impl Rng, size: f64) -> Placed {
        let points: Vec<PVec> = (0..60)
            .map(|_| {
                let d = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize();
                PVec::new((d.x * size) as f32, (d.y * size * 0.5) as f32, (d.z * size * 0.3) as f32)
            })
            .collect();
        let shape = SharedShape::convex_hull(&points).expect("hull");
        Placed {
            link: 0,
            query: Inside::Planes(Vec::new()),
            inside: Inside::Planes(Vec::new()),
            surface: shape.clone(),
            probes: Vec::new(),
            cells: Vec::new(),
            local: Isometry3::identity(),
            axes: Axes::of(&shape),
            shape,
            bound: size,
        }
    }

    /// The hull's vertices at pose `w`, straight from parry's triangle mesh of it.
    fn corners(p: &Placed, w: &Isometry3<f64>) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let (v, f) = p.shape.as_convex_polyhedron().unwrap().to_trimesh();
        (v.iter().map(|q| w * Point3::new(q.x as f64, q.y as f64, q.z as f64)).collect(), f)
    }

    /// A box hull with points on its faces and edges too: coplanar triangles that parry merges
    /// into one face, leaving vertices inside faces and along edges.
    fn box_hull_with_face_points() -> Placed {
        let mut points = Vec::new();
        for x in [-1.0f32, 0.0, 1.0] {
            for y in [-1.0f32, 0.0, 1.0] {
                for z in [-1.0f32, 0.0, 1.0] {
                    if x != 0.0 || y != 0.0 || z != 0.0 {
                        points.push(PVec::new(x * 0.02, y * 0.01, z * 0.005));
                    }
                }
            }
        }
        let mut hull = random_hull(&mut seed::rng(1), 0.02);
        hull.shape = SharedShape::convex_hull(&points).expect("hull");
        hull.axes = Axes::of(&hull.shape);
        hull
    }

    #[test]
    fn the_uphill_walk_finds_the_farthest_vertex() {
        let mut rng = seed::rng(3);
        let boxy = box_hull_with_face_points();
        for from in 0..boxy.axes.vertices.len() {
            for _ in 0..20 {
                let d = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let walked = d.dot(&boxy.axes.vertices[climb(&boxy.axes, &d, from)]);
                let best = boxy.axes.vertices.iter().map(|v| d.dot(v)).fold(f64::NEG_INFINITY, f64::max);
                assert!((walked - best).abs() < 1e-12, "from vertex {from}: walk {walked} against {best}");
            }
        }
        for _ in 0..20 {
            let hull = random_hull(&mut rng, 0.02);
            for _ in 0..50 {
                let d = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let from = rng.random_range(0..hull.axes.vertices.len());
                let walked = d.dot(&hull.axes.vertices[climb(&hull.axes, &d, from)]);
                let best = hull.axes.vertices.iter().map(|v| d.dot(v)).fold(f64::NEG_INFINITY, f64::max);
                assert!((walked - best).abs() < 1e-12, "walk {walked} against {best}");
            }
        }
    }

    /// Overlapping random hulls: the pruned separating-axis depth (Gauss-map edge pairs, uphill
    /// extents, then the pattern search) matches the least overlap over every face normal and
    /// every edge-pair cross product of parry's triangle meshes, each projected over all
    /// vertices (the exact penetration depth of two polyhedra).
    #[test]
    fn pruned_separating_axes_give_the_full_test_depth() {
        let mut rng = seed::rng(5);
        let mut compared = 0;
        for _ in 0..60 {
            let (a, b) = (random_hull(&mut rng, 0.02), random_hull(&mut rng, 0.015));
            let rot = |rng: &mut rand_chacha::ChaCha8Rng| {
                UnitQuaternion::from_euler_angles(rng.random_range(0.0..6.3), rng.random_range(0.0..6.3), rng.random_range(0.0..6.3))
            };
            let wa = Isometry3::from_parts(Translation3::identity(), rot(&mut rng));
            let offset = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize();
            let wb = Isometry3::from_parts(Translation3::from(offset * rng.random_range(0.005..0.025)), rot(&mut rng));
            let boxes = (a.shape.compute_aabb(&to_pose(&wa)), b.shape.compute_aabb(&to_pose(&wb)));
            let pair = PosedPair { wa, a: &a, wb, b: &b, boxes };
            let ours = separation_depth(&pair, None, 0.0);
            let ((va, fa), (vb, fb)) = (corners(&a, &wa), corners(&b, &wb));
            let normals = |v: &[Point3<f64>], f: &[[u32; 3]]| -> Vec<Vector3<f64>> {
                f.iter()
                    .filter_map(|t| {
                        (v[t[1] as usize] - v[t[0] as usize]).cross(&(v[t[2] as usize] - v[t[0] as usize])).try_normalize(1e-15)
                    })
                    .collect()
            };
            let edges = |v: &[Point3<f64>], f: &[[u32; 3]]| -> Vec<Vector3<f64>> {
                f.iter().flat_map(|t| (0..3).map(move |k| v[t[(k + 1) % 3] as usize] - v[t[k] as usize])).collect()
            };
            let mut axes = normals(&va, &fa);
            axes.extend(normals(&vb, &fb));
            for ea in edges(&va, &fa) {
                for eb in edges(&vb, &fb) {
                    axes.extend(ea.cross(&eb).try_normalize(1e-12));
                }
            }
            let span = |v: &[Point3<f64>], d: &Vector3<f64>| {
                v.iter().map(|p| p.coords.dot(d)).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x), hi.max(x)))
            };
            let full = axes
                .iter()
                .map(|d| {
                    let ((alo, ahi), (blo, bhi)) = (span(&va, d), span(&vb, d));
                    (ahi - blo).min(bhi - alo)
                })
                .fold(f64::INFINITY, f64::min)
                .max(0.0);
            if full > 0.0 {
                compared += 1;
            }
            // parry's f32 hulls are convex only to a few micrometres, so neither list is exact
            // to better than that; 10 um is 1 % of the tolerance the judge applies.
            assert!((ours - full).abs() <= 1e-5, "pruned {ours} against the full test {full}");
            // Against a tolerance (faces and edges near the overlap only, early exits) the
            // verdict is the same on either side of the depth.
            for tol in [full * 0.8, full * 1.25].into_iter().filter(|_| full > 1e-4) {
                let judged = separation_depth(&pair, None, tol);
                assert_eq!(judged <= tol, full <= tol, "depth {full}, tolerance {tol}: judged {judged}");
            }
        }
        assert!(compared >= 30, "only {compared} overlapping pairs");
    }
}
