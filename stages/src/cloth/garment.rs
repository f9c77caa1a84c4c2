//! Garments: procedural outlines for the built-in demo (rectangle, T-shirt, trousers), and the
//! preparation every garment goes through — one connected piece, manifold, decimated below the
//! vertex budget, normalized, laid front up.

use super::decimate::decimate;
use super::mesh::{largest_component, split_pinched_vertices, ClothMesh, ClothMeshError};
use super::V3;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// The built-in garment outlines (flat, two layers where a garment has a front and a back).
pub enum Outline {
    /// A single-layer rectangle.
    Rectangle,
    /// A T-shirt: front and back panels joined along the sides and shoulders.
    Tshirt,
    /// Trousers: two legs of front and back panels.
    Trousers,
}

impl Outline {
    /// Every outline, in the order recipes number them.
    pub const ALL: [Outline; 3] = [Outline::Rectangle, Outline::Tshirt, Outline::Trousers];

    /// The outline's name in recipes and garment ids.
    pub fn name(&self) -> &'static str {
        match self {
            Outline::Rectangle => "rectangle",
            Outline::Tshirt => "tshirt",
            Outline::Trousers => "trousers",
        }
    }

    /// The outline as a counter-clockwise polygon in a unit-height frame (x across, z along).
    pub(crate) fn polygon(&self) -> Vec<[f64; 2]> {
        match self {
            Outline::Rectangle => vec![[-0.6, -0.4], [0.6, -0.4], [0.6, 0.4], [-0.6, 0.4]],
            // Hem at z = -0.5, shoulders at z = 0.3, sleeves out to |x| = 0.75, a neck opening.
            Outline::Tshirt => vec![
                [-0.3, -0.5],
                [0.3, -0.5],
                [0.3, 0.05],
                [0.62, -0.12],
                [0.75, 0.12],
                [0.36, 0.42],
                [0.12, 0.5],
                [0.0, 0.42],
                [-0.12, 0.5],
                [-0.36, 0.42],
                [-0.75, 0.12],
                [-0.62, -0.12],
                [-0.3, 0.05],
            ],
            // Waist at z = 0.5, legs down to z = -0.5 with a crotch at z = 0.05.
            Outline::Trousers => vec![[-0.32, -0.5], [-0.06, -0.5], [0.0, 0.05], [0.06, -0.5], [0.32, -0.5], [0.26, 0.5], [-0.26, 0.5]],
        }
    }
}

/// A regular grid sheet of `cells_x` × `cells_z` cells in the x-z plane at y = 0, centred on the
/// origin, facing up.
pub fn grid_sheet(width: f64, depth: f64, cells_x: usize, cells_z: usize) -> (Vec<V3>, Vec<[u32; 3]>) {
    let id = |i: usize, k: usize| (k * (cells_x + 1) + i) as u32;
    let mut vertices = Vec::new();
    for k in 0..=cells_z {
        for i in 0..=cells_x {
            vertices.push(V3::new(width * (i as f64 / cells_x as f64 - 0.5), 0.0, depth * (k as f64 / cells_z as f64 - 0.5)));
        }
    }
    let mut triangles = Vec::new();
    for k in 0..cells_z {
        for i in 0..cells_x {
            let (a, b, c, d) = (id(i, k), id(i + 1, k), id(i + 1, k + 1), id(i, k + 1));
            // Alternate the diagonal so the sheet has no preferred shear direction.
            if (i + k) % 2 == 0 {
                triangles.push([a, c, b]);
                triangles.push([a, d, c]);
            } else {
                triangles.push([a, d, b]);
                triangles.push([b, d, c]);
            }
        }
    }
    (vertices, triangles)
}

fn inside(polygon: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut odd = false;
    let mut j = polygon.len() - 1;
    for i in 0..polygon.len() {
        let (a, b) = (polygon[i], polygon[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            odd = !odd;
        }
        j = i;
    }
    odd
}

/// A flat mesh of an outline scaled to `size` (du, its height), lying in the x-z plane at y = 0:
/// a lattice of near-equilateral triangles with spacing `spacing`, keeping the triangles whose
/// centroids fall inside, then only what makes a manifold of one piece.
pub fn outline_mesh(outline: Outline, size: f64, spacing: f64) -> (Vec<V3>, Vec<[u32; 3]>) {
    let polygon: Vec<[f64; 2]> = outline.polygon().iter().map(|p| [p[0] * size, p[1] * size]).collect();
    let (lo, hi) = polygon.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), p| {
        ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
    });
    let row = spacing * 3f64.sqrt() / 2.0;
    let rows = ((hi[1] - lo[1]) / row).ceil() as usize + 1;
    let cols = ((hi[0] - lo[0]) / spacing).ceil() as usize + 2;
    let point = |r: usize, c: usize| {
        let shift = if r % 2 == 1 { 0.5 * spacing } else { 0.0 };
        [lo[0] - 0.5 * spacing + c as f64 * spacing + shift, lo[1] + r as f64 * row]
    };
    let id = |r: usize, c: usize| (r * cols + c) as u32;
    let mut triangles = Vec::new();
    for r in 0..rows - 1 {
        for c in 0..cols - 1 {
            // Two triangles per lattice cell; which diagonal depends on the row parity.
            let quads = if r % 2 == 0 {
                [[id(r, c), id(r, c + 1), id(r + 1, c)], [id(r, c + 1), id(r + 1, c + 1), id(r + 1, c)]]
            } else {
                [[id(r, c), id(r + 1, c + 1), id(r + 1, c)], [id(r, c), id(r, c + 1), id(r + 1, c + 1)]]
            };
            for t in quads {
                let ps = t.map(|v| point(v as usize / cols, v as usize % cols));
                let centroid = [(ps[0][0] + ps[1][0] + ps[2][0]) / 3.0, (ps[0][1] + ps[1][1] + ps[2][1]) / 3.0];
                if inside(&polygon, centroid) {
                    triangles.push(t);
                }
            }
        }
    }
    let vertices: Vec<V3> = (0..rows * cols).map(|v| point(v / cols, v % cols)).map(|p| V3::new(p[0], 0.0, p[1])).collect();
    // Lattice triangles point so that their normal is -y; flip them to face up (+y).
    let triangles: Vec<[u32; 3]> = triangles.into_iter().map(|t| [t[0], t[2], t[1]]).collect();
    let triangles = drop_bowties(vertices.len(), triangles);
    largest_component(&vertices, &triangles)
}

/// Where clipping leaves two fans meeting at one vertex, keeps only the larger fan.
fn drop_bowties(vertex_count: usize, mut triangles: Vec<[u32; 3]>) -> Vec<[u32; 3]> {
    loop {
        let mut incident: Vec<Vec<usize>> = vec![Vec::new(); vertex_count];
        for (t, tri) in triangles.iter().enumerate() {
            for &v in tri {
                incident[v as usize].push(t);
            }
        }
        let mut drop = vec![false; triangles.len()];
        let mut changed = false;
        for (v, faces) in incident.iter().enumerate() {
            if faces.len() < 2 {
                continue;
            }
            // Group the faces at v by shared edges through v.
            let mut group: Vec<usize> = (0..faces.len()).collect();
            let shares = |a: &[u32; 3], b: &[u32; 3]| a.iter().filter(|&&w| w != v as u32 && b.contains(&w)).count() > 0;
            for _ in 0..faces.len() {
                for i in 0..faces.len() {
                    for j in 0..faces.len() {
                        if shares(&triangles[faces[i]], &triangles[faces[j]]) && group[j] < group[i] {
                            group[i] = group[j];
                        }
                    }
                }
            }
            let mut sizes = std::collections::BTreeMap::<usize, usize>::new();
            for &g in &group {
                *sizes.entry(g).or_default() += 1;
            }
            if sizes.len() > 1 {
                let keep = *sizes.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0))).unwrap().0;
                for (i, &g) in group.iter().enumerate() {
                    if g != keep {
                        drop[faces[i]] = true;
                        changed = true;
                    }
                }
            }
        }
        if !changed {
            return triangles;
        }
        triangles = triangles.into_iter().zip(drop).filter(|(_, d)| !d).map(|(t, _)| t).collect();
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// How a garment mesh is prepared: normalization to `size` and decimation to a vertex budget.
pub struct GarmentParams {
    /// Vertex budget; larger garments are decimated (DiffCloth keeps garments under 3500).
    pub max_vertices: usize,
    /// Longest side of the garment once laid flat (du, DiffCloth's length unit).
    pub size: f64,
    /// Edges shorter than this fraction of the mean edge are collapsed.
    pub min_edge: f64,
}

impl Default for GarmentParams {
    fn default() -> Self {
        GarmentParams { max_vertices: 3500, size: 10.0, min_edge: 0.3 }
    }
}

// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
/// Why a garment mesh cannot be simulated.
pub enum GarmentError {
    #[error("not a usable cloth mesh: {0}")]
    /// The mesh is not a usable cloth mesh.
    Mesh(#[from] ClothMeshError),
    #[error("decimation to {budget} vertices left {left}")]
    /// Decimation stopped above the vertex budget (`left` vertices for a `budget`).
    Decimation { budget: usize, left: usize },
}

/// Makes a garment simulation-ready: keeps the largest connected piece, gives pinched vertices
/// (two fans touching at a point, which moves no geometry) one copy per fan, checks the rest is a
/// manifold (an edge on three or more triangles is an error, not something repaired), decimates it below the
/// vertex budget, centres it, turns its thinnest principal axis up (+y, so a shirt lies front
/// up) and scales its longest horizontal extent to `size`.
pub fn prepare(vertices: &[V3], triangles: &[[u32; 3]], params: &GarmentParams) -> Result<ClothMesh, GarmentError> {
    let (mut vertices, mut triangles) = largest_component(vertices, triangles);
    split_pinched_vertices(&mut vertices, &mut triangles);
    let (vertices, triangles) = largest_component(&vertices, &triangles);
    let mesh = ClothMesh::new(vertices, triangles)?;
    let (vertices, triangles) = decimate(&mesh.rest, &mesh.triangles, params.max_vertices, params.min_edge);
    if vertices.len() > params.max_vertices {
        return Err(GarmentError::Decimation { budget: params.max_vertices, left: vertices.len() });
    }
    let mesh = ClothMesh::new(vertices, triangles)?;
    let laid = front_up(&mesh);
    let (lo, hi) = bounds(&laid);
    let extent = (hi.x - lo.x).max(hi.z - lo.z).max(1e-12);
    let scale = params.size / extent;
    let centre = V3::new(0.5 * (lo.x + hi.x), lo.y, 0.5 * (lo.z + hi.z));
    let rest = laid.iter().map(|p| (p - centre) * scale).collect();
    Ok(ClothMesh { rest, ..mesh })
}

fn bounds(points: &[V3]) -> (V3, V3) {
    points.iter().fold((V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY)), |(lo, hi), p| (lo.inf(p), hi.sup(p)))
}

/// Rotates the mesh so its area-weighted principal axes are x (longest), y (thinnest, pointing
/// along the mean face normal) and z.
fn front_up(mesh: &ClothMesh) -> Vec<V3> {
    let mut centre = V3::zeros();
    let mut total = 0.0;
    let mut normal_sum = V3::zeros();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = tri.map(|v| mesh.rest[v as usize]);
        let area = mesh.rest_area(t);
        centre += (a + b + c) * (area / 3.0);
        total += area;
        normal_sum += (b - a).cross(&(c - a)) * 0.5;
    }
    let centre = centre / total.max(1e-30);
    let mut cov = nalgebra::Matrix3::<f64>::zeros();
    for (t, tri) in mesh.triangles.iter().enumerate() {
        let area = mesh.rest_area(t);
        for &v in tri {
            let d = mesh.rest[v as usize] - centre;
            cov += d * d.transpose() * (area / 3.0);
        }
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let long: V3 = eig.eigenvectors.column(order[0]).into();
    let mut up: V3 = eig.eigenvectors.column(order[2]).into();
    if up.dot(&normal_sum) < 0.0 {
        up = -up;
    }
    let across = long.cross(&up).normalize();
    let long = up.cross(&across);
    mesh.rest
        .iter()
        .map(|p| {
            let d = p - centre;
            V3::new(d.dot(&long), d.dot(&up), d.dot(&across))
        })
        .collect()
}

/// A two-layer garment of an outline, `gap` thick: the outline's flat mesh as the front, a copy
/// as the back, sewn together along the outline except its lowest edge (left open, as a hem).
/// Garment files are layered like this (a shirt's front lies on its back), and their layers
/// pressing on each other are most of what a step costs, so this is the stand-in that `plan`
/// times when no garment file is at hand; a flat outline costs several times less.
pub fn layered_mesh(outline: Outline, size: f64, spacing: f64, gap: f64) -> Result<(Vec<V3>, Vec<[u32; 3]>), ClothMeshError> {
    let (v, f) = outline_mesh(outline, size, spacing);
    let front = ClothMesh::new(v, f)?;
    let hem = front.rest.iter().map(|p| p.z).fold(f64::INFINITY, f64::min) + 0.5 * spacing;
    let mut sewn: Vec<bool> = front.boundary_vertices().iter().zip(&front.rest).map(|(&on, p)| on && p.z > hem).collect();
    // An inner edge between two sewn vertices (a chord across a narrow part) would be shared by
    // both layers: leave one end open there.
    for e in front.edges.iter().filter(|e| !e.is_boundary()) {
        if sewn[e.v[0] as usize] && sewn[e.v[1] as usize] {
            sewn[e.v[1] as usize] = false;
        }
    }
    let mut vertices: Vec<V3> = front.rest.iter().zip(&sewn).map(|(p, &s)| V3::new(p.x, if s { 0.5 * gap } else { gap }, p.z)).collect();
    let back: Vec<u32> = (0..front.rest.len())
        .map(|v| {
            if sewn[v] {
                v as u32
            } else {
                vertices.push(V3::new(front.rest[v].x, 0.0, front.rest[v].z));
                (vertices.len() - 1) as u32
            }
        })
        .collect();
    let mut all = front.triangles.clone();
    // The back faces down: its triangles turn the other way.
    all.extend(front.triangles.iter().map(|t| [back[t[0] as usize], back[t[2] as usize], back[t[1] as usize]]));
    Ok((vertices, all))
}
