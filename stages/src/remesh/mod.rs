//! Watertight manifold remesh: any input mesh in the unit box becomes one closed, oriented
//! 2-manifold within a face budget.
//!
//! Three routes, chosen per mesh:
//! - the input already is an oriented closed manifold (manifold3d accepts it): keep its exact
//!   geometry, union overlapping pieces, drop negligible ones, simplify to the budget;
//! - the input is such a manifold but for holes (an open scan): close each hole with a faired
//!   patch ([`holes`]) and keep the rest of its geometry the same way;
//! - anything else (open, soup, non-manifold, self-intersecting): rebuild it from its distance
//!   field signed by the generalized winding number (`winding`, [`field`]), which closes holes
//!   instead of leaking through them, with marching tetrahedra (`tetra`), then the same union /
//!   budget steps. An input that encloses nothing by that test (a sheet) is thickened into a
//!   plate from a flood-filled distance field instead.

pub mod field;
mod holes;
mod orient;
pub(crate) mod tetra;
pub(crate) mod winding;

use crate::deadline::{Deadline, TimedOut};
use crate::mesh::TriMesh;
use crate::py;
use pyo3::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
/// The remesh stage's settings (`[remesh]` in a recipe).
pub struct RemeshParams {
    /// Grid cells across the unit box for rebuilt meshes.
    pub resolution: usize,
    /// Outward offset of a rebuilt surface, in grid cells (0: on the input's own surface).
    pub offset_cells: f64,
    /// Offset used instead when the input encloses nothing (sheets, soups, leaky open meshes):
    /// the surface is thickened into a solid plate of twice this many cells.
    pub shell_offset_cells: f64,
    /// Most faces an output may have.
    pub face_budget: usize,
    /// Disjoint pieces with less than this fraction of the total volume are dropped (0: keep
    /// all; a positive value changes the object, so it is off by default).
    pub min_piece_volume_fraction: f64,
    /// First simplification tolerance tried when over budget (unit-box units; doubled as needed).
    pub simplify_tolerance: f64,
    /// How a rebuilt mesh tells inside from outside.
    pub inside: InsideTest,
    /// Holes whose least-area cap covers at most this fraction of the closed area are closed
    /// with a faired patch before anything else (0: never); larger openings are left to the
    /// rebuilt route's cap.
    pub fill_holes_up_to: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// The inside test of the rebuilt route.
pub enum InsideTest {
    /// Generalized winding number above 1/2 (the default): holes are capped, overlaps and soups
    /// are united, a closed input comes back on its own surface (`offset_cells = 0`).
    #[default]
    Winding,
    /// Everything a flood fill from the box boundary cannot reach (the first route, kept for
    /// comparison; needs `offset_cells` >= 0.5): leaks through holes wider than about two
    /// offsets, inflating or hollowing open scans.
    FloodFill,
}

impl RemeshParams {
    /// Checks every key; the error names it.
    pub fn validate(&self) -> Result<(), crate::params::ParamError> {
        use crate::params::require;
        require((8..=512).contains(&self.resolution), "resolution", || format!("must be in 8..=512, got {}", self.resolution))?;
        require((0.0..=8.0).contains(&self.offset_cells), "offset_cells", || format!("must be in [0, 8], got {}", self.offset_cells))?;
        require(self.inside != InsideTest::FloodFill || self.offset_cells >= 0.5, "offset_cells", || {
            format!("must be at least 0.5 with inside = \"flood_fill\" (closed inputs leak below), got {}", self.offset_cells)
        })?;
        require((0.5..=16.0).contains(&self.shell_offset_cells), "shell_offset_cells", || {
            format!("must be in [0.5, 16], got {}", self.shell_offset_cells)
        })?;
        require((100..=10_000_000).contains(&self.face_budget), "face_budget", || {
            format!("must be in 100..=10000000, got {}", self.face_budget)
        })?;
        require((0.0..1.0).contains(&self.min_piece_volume_fraction), "min_piece_volume_fraction", || {
            format!("must be in [0, 1), got {}", self.min_piece_volume_fraction)
        })?;
        require((0.0..=0.5).contains(&self.fill_holes_up_to), "fill_holes_up_to", || {
            format!("must be in [0, 0.5] (a fraction of the closed area), got {}", self.fill_holes_up_to)
        })?;
        // Simplification doubles its tolerance until the budget is met: from 0 it never would.
        require(self.simplify_tolerance > 0.0 && self.simplify_tolerance <= 0.05, "simplify_tolerance", || {
            format!("must be in (0, 0.05] (unit-box units), got {}", self.simplify_tolerance)
        })
    }
}

impl RemeshParams {
    /// The first rebuilt route, kept for comparison: the defaults with a flood-filled inside
    /// test on a surface offset 0.6 cells outward.
    pub fn flood_fill() -> Self {
        Self { inside: InsideTest::FloodFill, offset_cells: 0.6, ..Self::default() }
    }
}

impl Default for RemeshParams {
    fn default() -> Self {
        Self {
            resolution: 96,
            offset_cells: 0.0,
            shell_offset_cells: 2.0,
            face_budget: 20_000,
            min_piece_volume_fraction: 0.0,
            simplify_tolerance: 2e-4,
            inside: InsideTest::Winding,
            fill_holes_up_to: 0.1,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// How a remeshed object came out of the remesh stage.
pub enum Route {
    /// The input was already a closed oriented manifold; its geometry is kept.
    Kept,
    /// The input was a closed oriented manifold but for holes: they were closed with faired
    /// patches and the rest of its geometry is kept.
    Filled,
    /// The input was rebuilt from a distance field.
    Rebuilt,
}

impl Route {
    /// The name used in manifests and shards (same as the serde name).
    pub fn as_str(self) -> &'static str {
        match self {
            Route::Kept => "kept",
            Route::Filled => "filled",
            Route::Rebuilt => "rebuilt",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
/// The remesh stage's output.
pub struct Remeshed {
    /// The watertight mesh.
    pub mesh: TriMesh,
    /// Kept or rebuilt.
    pub route: Route,
    /// Connected pieces after overlapping ones were united.
    pub(crate) pieces_in: usize,
    /// Pieces kept (the others held less than `min_piece_volume_fraction` of the volume).
    pub(crate) pieces_out: usize,
    /// Simplification tolerance that met the face budget (0 when none was needed).
    pub(crate) simplify_tolerance: f64,
    /// Faces whose winding was turned to make the input consistently oriented (kept route).
    pub(crate) reoriented_faces: usize,
    /// Holes closed with a faired patch, and holes left open (to the rebuilt route's cap).
    pub(crate) holes: (usize, usize),
}

type Finished = (Vec<u8>, Vec<u8>, usize, usize, f64);

/// Why a remesh failed.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RemeshError {
    /// A manifold3d finishing helper raised.
    #[error(transparent)]
    Python(#[from] crate::py::PythonError),
    /// The rebuilt surface did not come out a closed manifold.
    #[error("level-set mesh could not be finished")]
    Unfinished,
    /// The rebuild ran past the stage's time limit.
    #[error("remesh")]
    TimedOut(#[from] crate::deadline::TimedOut),
}

/// Call one of the Python finishing helpers (`repair_if_manifold`, `finish_level_set`).
fn finish(helper: &'static str, m: &TriMesh, params: &RemeshParams) -> Result<Option<Finished>, RemeshError> {
    py::with_helpers(|py, helpers| {
        helpers
            .getattr(helper)?
            .call1((
                py::bytes(py, &m.vertex_bytes()),
                py::bytes(py, &m.face_bytes()),
                params.face_budget,
                params.min_piece_volume_fraction,
                params.simplify_tolerance,
            ))?
            .extract()
    })
    .map_err(RemeshError::from)
}

fn finish_rebuilt(surface: &TriMesh, params: &RemeshParams) -> Result<Finished, RemeshError> {
    finish("finish_level_set", surface, params)?.ok_or(RemeshError::Unfinished)
}

/// A closed, oriented, manifold mesh of `mesh`: the input itself when it already is one, else a rebuild from its distance field.
/// A rebuild gives up with [`RemeshError::TimedOut`] once `deadline` has passed.
pub fn remesh(mesh: &TriMesh, params: &RemeshParams, deadline: Deadline) -> Result<Remeshed, RemeshError> {
    let mut reoriented_faces = 0;
    let kept = match finish("repair_if_manifold", mesh, params)? {
        Some(done) => Some(done),
        // A closed mesh whose only fault is the winding of some faces is kept exactly too.
        None => match orient::orient_consistently(mesh) {
            Some((oriented, flipped)) if flipped > 0 => {
                let done = finish("repair_if_manifold", &oriented, params)?;
                reoriented_faces = if done.is_some() { flipped } else { 0 };
                done
            }
            _ => None,
        },
    };
    let (route, finished, holes) = match kept {
        Some(done) => (Route::Kept, done, (0, 0)),
        None => {
            // Welded and wound like its neighbours once, for both the hole filling and the
            // winding field. Closed holes help either way: a mesh that then is a closed
            // manifold is kept, and one that still is not gives the winding number a cap that
            // follows the surface.
            let loose = orient::orient_loosely(&mesh.welded());
            let filled = holes::fill(&loose, params.fill_holes_up_to, deadline)?;
            let counts = (filled.filled, filled.left_open);
            let closed =
                if filled.filled > 0 && filled.left_open == 0 { finish("repair_if_manifold", &filled.mesh, params)? } else { None };
            match closed {
                Some(done) => (Route::Filled, done, counts),
                None => (Route::Rebuilt, finish_rebuilt(&rebuild_within_budget(&filled.mesh, params, deadline)?, params)?, counts),
            }
        }
    };
    let (vb, fb, pieces_in, pieces_out, simplify_tolerance) = finished;
    Ok(Remeshed { mesh: TriMesh::from_bytes(&vb, &fb), route, pieces_in, pieces_out, simplify_tolerance, reoriented_faces, holes })
}

/// Extraction makes about this many times more faces than simplification can remove cheaply
/// and without eating thin walls; beyond it the grid is coarsened instead.
const MAX_OVERSHOOT: f64 = 4.0;

/// Extracted faces per unit of input area and squared resolution, an upper bound: 5.5 to 9.5
/// over the shared meshes with holes punched in them (the output's area differs from the
/// input's where pieces overlap or holes are capped).
const MAX_FACES_PER_AREA: f64 = 10.0;

/// [`rebuild_surface`] at the recipe's resolution, or at a coarser one when that would make far
/// more faces than the budget (large-area inputs such as triangle soups and most scans at the
/// default resolution): triangle count grows with the square of the resolution, so one
/// extraction at the right resolution lands near the target.
///
/// Where the input's area cannot rule that out, the count is first measured on a probe at half
/// the resolution (about a quarter of the work), so that an input over budget is rebuilt once at
/// the resolution that fits instead of twice. Should the rebuild still overshoot, or fall far
/// short, it is redone once more from its own count.
pub(crate) fn rebuild_within_budget(mesh: &TriMesh, params: &RemeshParams, deadline: Deadline) -> Result<TriMesh, TimedOut> {
    let target = MAX_OVERSHOOT * params.face_budget as f64;
    let at = |resolution: usize| RemeshParams { resolution, ..params.clone() };
    // The resolution at which `faces` at `resolution` would have become 95 % of `target` (the
    // count does not grow exactly with the square: aiming at the target itself overshot it about
    // half the time, and each overshoot costs one more rebuild).
    let fitting = |resolution: usize, faces: usize| ((resolution as f64 * (0.95 * target / faces as f64).sqrt()) as usize).max(16);
    let mut resolution = params.resolution;
    let surely_within = MAX_FACES_PER_AREA * mesh.surface_area() * (resolution as f64).powi(2) <= target;
    let probe_resolution = resolution / 2;
    if !surely_within && probe_resolution >= 16 {
        let probe = rebuild_surface(mesh, &at(probe_resolution), deadline)?;
        let predicted = probe.faces.len() as f64 * (resolution as f64 / probe_resolution as f64).powi(2);
        if predicted > target {
            resolution = fitting(probe_resolution, probe.faces.len());
        }
    }
    let surface = rebuild_surface(mesh, &at(resolution), deadline)?;
    // One correction from the count just made: coarser when it overshoots, finer (up to the
    // recipe's) when a probe's prediction left it far under (a soup's count grows slower than
    // the square of the resolution).
    let faces = surface.faces.len();
    let corrected = if faces as f64 > target {
        fitting(resolution, faces)
    } else if resolution < params.resolution && (faces as f64) < target / 2.0 {
        fitting(resolution, faces).min(params.resolution)
    } else {
        resolution
    };
    if corrected == resolution {
        return Ok(surface);
    }
    rebuild_surface(mesh, &at(corrected), deadline)
}

/// The rebuilt route without the Python finishing steps: a closed surface from a field of
/// `mesh`, which the winding number wants welded and wound like its neighbours
/// (`orient_loosely`; [`remesh`] does that once for all its attempts).
pub(crate) fn rebuild_surface(mesh: &TriMesh, params: &RemeshParams, deadline: Deadline) -> Result<TriMesh, TimedOut> {
    let h = 1.0 / params.resolution as f64;
    let (grid, interior) = match params.inside {
        InsideTest::Winding => field::winding_field(mesh, h, params.offset_cells * h, deadline)?,
        InsideTest::FloodFill => field::solid_field_counting(mesh, h, params.offset_cells * h),
    };
    deadline.check()?;
    if interior > 0 {
        let surface = tetra::extract(&grid);
        return Ok(match params.inside {
            InsideTest::Winding => without_specks(surface),
            InsideTest::FloodFill => surface,
        });
    }
    let shell = field::solid_field(mesh, h, params.shell_offset_cells * h);
    deadline.check()?;
    Ok(tetra::extract(&shell))
}

/// Closed pieces (islands or voids) enclosing less than this share of the largest one's volume
/// are dropped from a winding-number surface.
const SPECK_FRACTION: f64 = 0.01;

/// The surface without its specks: where a soup's faces cross, the winding number wanders around
/// 1/2 and the level set leaves grid-sized islands and bubbles (22 of them in the shared soup),
/// on which no cloud point can be stepped inward. Pieces are the connected components of the
/// extraction (it shares vertices along grid edges); a void counts by its volume's magnitude.
fn without_specks(surface: TriMesh) -> TriMesh {
    let (piece, count) = surface.face_pieces();
    let mut volume = vec![0.0_f64; count];
    for (t, &p) in surface.faces.iter().zip(&piece) {
        let [a, b, c] = t.map(|i| surface.vertices[i as usize]);
        volume[p] += crate::mesh::dot(a, crate::mesh::cross(b, c)) / 6.0;
    }
    let largest = volume.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let faces: Vec<[u32; 3]> =
        surface.faces.iter().zip(&piece).filter(|(_, &p)| volume[p].abs() >= SPECK_FRACTION * largest).map(|(t, _)| *t).collect();
    // Vertices of dropped pieces are left out, so every vertex is used.
    let mut index = vec![u32::MAX; surface.vertices.len()];
    let mut vertices = Vec::new();
    let faces = faces
        .iter()
        .map(|t| {
            t.map(|i| {
                if index[i as usize] == u32::MAX {
                    index[i as usize] = vertices.len() as u32;
                    vertices.push(surface.vertices[i as usize]);
                }
                index[i as usize]
            })
        })
        .collect();
    TriMesh { vertices, faces }
}

/// Mesh an analytic signed distance (negative inside) over `[lo, hi]`, then finish it like a
/// rebuilt mesh. Used for procedural objects.
pub(crate) fn mesh_sdf(
    lo: [f64; 3],
    hi: [f64; 3],
    sdf: impl Fn([f64; 3]) -> f64 + Sync,
    params: &RemeshParams,
) -> Result<TriMesh, RemeshError> {
    let h = 1.0 / params.resolution as f64;
    let surface = tetra::extract(&field::Grid::sample(lo, hi, h, sdf));
    let (vb, fb, ..) = finish_rebuilt(&surface, params)?;
    Ok(TriMesh::from_bytes(&vb, &fb))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::norm;
    use rand::Rng;

    /// What [`remesh`] hands the rebuild: welded, wound like its neighbours.
    fn loose(mesh: &TriMesh) -> TriMesh {
        orient::orient_loosely(&mesh.welded())
    }

    /// A sphere of radius 0.4 in the unit box with a scan-like hole in its top, rebuilt without
    /// the Python finishing steps: the hole is capped, not leaked through.
    fn holed_sphere_error(fraction: f64) -> (f64, f64) {
        let sphere = winding::tests::sphere(0.4, 48).transformed(|p| [p[0] + 0.5, p[1] + 0.5, p[2] + 0.5]);
        let open = loose(&sphere.with_hole([0.5, 0.5, 0.9], fraction));
        assert_eq!(open.faces.len() < sphere.faces.len(), fraction > 0.0);
        let out = rebuild_surface(&open, &RemeshParams::default(), Deadline::none()).unwrap();
        let exact = crate::mass::mass_properties(&sphere).volume;
        let volume = crate::mass::mass_properties(&out).volume;
        let worst = out.vertices.iter().map(|&v| (norm([v[0] - 0.5, v[1] - 0.5, v[2] - 0.5]) - 0.4).abs()).fold(0.0, f64::max);
        ((volume - exact) / exact, worst / 3f64.sqrt() * 1.25)
    }

    #[test]
    fn a_triangle_soup_is_rebuilt_closed_and_oriented() {
        // Disjoint random triangles, the kind of input whose winding number passes 1/2 right
        // beside its outermost faces, out to the edge of the grid.
        let mut rng = crate::seed::rng(3);
        let mut soup = TriMesh { vertices: Vec::new(), faces: Vec::new() };
        for t in 0..60u32 {
            let centre: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.3..0.3));
            for _ in 0..3 {
                soup.vertices.push(std::array::from_fn(|k| centre[k] + rng.random_range(-0.25..0.25)));
            }
            soup.faces.push([3 * t, 3 * t + 1, 3 * t + 2]);
        }
        let out = rebuild_surface(&loose(&soup), &RemeshParams { resolution: 48, ..RemeshParams::default() }, Deadline::none()).unwrap();
        assert!(!out.faces.is_empty());
        assert!(tetra::tests::closed_and_oriented(&out));
    }

    #[test]
    fn a_sphere_with_a_hole_is_closed_over_it() {
        for fraction in [0.0, 0.01, 0.05] {
            let (dv, dh) = holed_sphere_error(fraction);
            eprintln!("hole {fraction}: volume {:.3} %, worst distance {:.3} % of the diagonal", 100.0 * dv, 100.0 * dh);
            assert!(dv.abs() < 0.03, "hole {fraction}: volume off by {dv}");
        }
    }

    #[test]
    fn an_input_over_budget_is_rebuilt_near_the_budget_not_far_under_or_over() {
        // Budgets that the sphere at the recipe's resolution overshoots by about 4x and 16x.
        let sphere = winding::tests::sphere(0.4, 48).transformed(|p| [p[0] + 0.5, p[1] + 0.5, p[2] + 0.5]);
        let open = loose(&sphere.with_hole([0.5, 0.5, 0.9], 0.01));
        let full = rebuild_surface(&open, &RemeshParams::default(), Deadline::none()).unwrap().faces.len();
        for overshoot in [4.0, 16.0] {
            let budget = (full as f64 / overshoot / MAX_OVERSHOOT) as usize;
            let params = RemeshParams { face_budget: budget, ..RemeshParams::default() };
            let out = rebuild_within_budget(&open, &params, Deadline::none()).unwrap();
            let target = MAX_OVERSHOOT * budget as f64;
            let ratio = out.faces.len() as f64 / target;
            eprintln!("{full} faces at full resolution, target {target}: {} faces ({ratio:.2} of it)", out.faces.len());
            assert!((0.5..=1.0).contains(&ratio), "{} faces for a target of {target}", out.faces.len());
            assert!(tetra::tests::closed_and_oriented(&out));
        }
    }
}
