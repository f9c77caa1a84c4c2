//! The object stages as pure functions, and the seed tree that makes them reproducible:
//! `prepare` (validate, normalize to the unit box, remesh, volume check, recentre at the centre
//! of mass, mass properties, the joint of an articulated object), `cloud` (surface points with
//! inward normals, regions, moving-part ids) and the label scene of a prepared object at one
//! size. Runs, `plan`, `validate`, `report` and the benchmarks all call these, so none of them
//! rebuilds the chain by hand. Loading files and caching stay in the pipeline.

use crate::articulated::{self, Articulation, ArticulationError, Joint, JointKind};
use crate::deadline::{Deadline, TimedOut};
use crate::mass::{mass_properties, MassProperties};
use crate::normalize::{unit_box, Similarity};
use crate::params::{require, ParamError};
use crate::remesh::{remesh, RemeshError, RemeshParams, Route};
use crate::rigid::scene::{Scene, SceneError};
use crate::surface::{self, CloudParams, PointCloud};
use crate::validate::InvalidMesh;
use crate::{regions, seed, validate, TriMesh};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Limits and physical constants of the object stages (the recipe's `[objects]` section).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObjectParams {
    /// Larger inputs are refused before any work.
    pub max_input_faces: usize,
    /// Objects whose remeshed volume in the unit box is below this are dropped (0: off). A
    /// volume rule drops markers, screwdrivers and plates, so the default leaves it off and
    /// relies on `min_thickness`.
    pub min_volume: f64,
    /// Objects whose mean thickness (2 x volume / surface area: a plate's thickness, a rod's
    /// radius), as a fraction of the longest edge, is below this are dropped: sheets with no
    /// inside, not thin solids. The default 0.002 is 0.1 mm at the smallest default size
    /// (5 cm); a marker (radius 4 % of its length) is 0.04, a 2 mm plate of 20 cm 0.01.
    pub min_thickness: f64,
    /// kg / m^3, for mass and inertia.
    pub density: f64,
    /// Seconds each object stage (prepare, decompose, cloud, labels) may take before the object
    /// is failed; such a failure is not cached. Left out of the recipe hash and the cache keys:
    /// it does not change what a finished stage makes.
    #[serde(skip_serializing)]
    pub timeout_s: f64,
}

impl ObjectParams {
    /// Checks every key; the error names it.
    pub fn validate(&self) -> Result<(), ParamError> {
        require(self.density > 0.0 && self.density.is_finite(), "density", || format!("must be a positive number, got {}", self.density))?;
        require(self.timeout_s > 0.0 && self.timeout_s.is_finite(), "timeout_s", || {
            format!("must be a positive number of seconds, got {}", self.timeout_s)
        })?;
        require(self.max_input_faces >= 4, "max_input_faces", || format!("must be at least 4, got {}", self.max_input_faces))?;
        require((0.0..1.0).contains(&self.min_volume), "min_volume", || "must be in [0, 1) (a fraction of the unit box)".into())?;
        require((0.0..0.5).contains(&self.min_thickness), "min_thickness", || {
            format!("must be in [0, 0.5) (a fraction of the longest edge), got {}", self.min_thickness)
        })
    }
}

impl Default for ObjectParams {
    fn default() -> Self {
        Self { max_input_faces: 2_000_000, min_volume: 0.0, min_thickness: 0.002, density: 1000.0, timeout_s: 600.0 }
    }
}

/// Object sizes (longest bounding-box edge, metres): a fixed list, or `count` draws in [min, max].
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scales {
    /// Exact sizes to use instead of drawing (`count` is ignored then).
    pub values: Option<Vec<f64>>,
    /// Sizes per object.
    pub count: usize,
    /// Smallest longest-edge (m).
    pub min: f64,
    /// Largest longest-edge (m).
    pub max: f64,
}

impl Default for Scales {
    fn default() -> Self {
        Self { values: None, count: 4, min: 0.05, max: 0.4 }
    }
}

/// The seeds of one object, all from the recipe seed and the object id only (never from thread
/// count, order or where a run starts):
///
/// ```text
/// recipe seed ─┬─ [id]            object ─┬─ ["cloud"]                       surface samples
///              │                          ├─ ["regions"]                     k-means regions
///              │                          └─ ["labels", hand, scale index]   rigid labels
///              └─ [id, "scales"]  the object's sizes
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObjectSeeds {
    /// The object's own seed, from the recipe seed and its id.
    pub object: u64,
    scales: u64,
}

impl ObjectSeeds {
    /// The seeds of object `id` under `recipe_seed`.
    pub fn new(recipe_seed: u64, id: &str) -> ObjectSeeds {
        ObjectSeeds { object: seed::derive(recipe_seed, &[id]), scales: seed::derive(recipe_seed, &[id, "scales"]) }
    }

    /// Seed of the surface cloud.
    pub fn cloud(&self) -> u64 {
        seed::derive(self.object, &["cloud"])
    }

    /// Seed of the k-means regions.
    pub fn regions(&self) -> u64 {
        seed::derive(self.object, &["regions"])
    }

    /// Seed of hand `hand`'s labels at size number `scale_index`.
    pub fn labels(&self, hand: &str, scale_index: usize) -> u64 {
        seed::derive(self.object, &["labels", hand, &scale_index.to_string()])
    }

    /// The object's sizes: the recipe's list, or sorted uniform draws.
    pub fn sizes(&self, scales: &Scales) -> Vec<f64> {
        if let Some(v) = &scales.values {
            return v.clone();
        }
        let mut rng = seed::rng(self.scales);
        let mut s: Vec<f64> = (0..scales.count).map(|_| rng.random_range(scales.min..=scales.max)).collect();
        s.sort_by(f64::total_cmp);
        s
    }
}

/// The remeshed object in its unit frame: bounding box normalized, then centre of mass at 0.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Prepared {
    /// The watertight mesh in the unit frame.
    pub mesh: TriMesh,
    /// Hash of the mesh (cache key of what depends on it).
    pub mesh_hash: String,
    /// The source frame to the normalized frame.
    pub similarity: Similarity,
    /// Centre of mass in the normalized (pre-recentring) frame.
    pub com_unit: [f64; 3],
    /// Mass properties at unit density in this frame.
    pub mass_unit: MassProperties,
    /// Whether the input was kept, filled or rebuilt.
    pub route: Route,
    pub(crate) input_faces: usize,
    /// What the remesh and checks changed or noticed.
    pub notes: Vec<String>,
    /// For articulated objects: the joint and the moving part's mass properties, this frame.
    #[serde(default)]
    pub articulation: Option<Articulation>,
}

/// The cloud stage's output.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cloud {
    /// The oriented surface cloud.
    pub cloud: PointCloud,
    /// k-means region of each point.
    pub regions: Vec<u16>,
    /// For articulated objects: 1 where a point lies on the moving part, else 0.
    #[serde(default)]
    pub part_ids: Vec<u8>,
    /// 1 where a point lies on a feature too thin for the inward step at one of the object's
    /// sizes (its step is not vouched for), else 0; empty when every point's step holds.
    #[serde(default)]
    pub thin: Vec<u8>,
}

/// How an articulated object's source describes its moving part: the joint, and which points
/// (in the source frame) lie on the part.
pub struct PartSource<'a> {
    /// The joint, in the source frame.
    pub joint: &'a Joint,
    /// Whether a source-frame point lies on the moving part.
    pub on_part: &'a dyn Fn([f64; 3]) -> bool,
}

/// Why an object cannot become training data; the text is what the run manifest records.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ObjectError {
    #[error(transparent)]
    Invalid(#[from] InvalidMesh),
    #[error(transparent)]
    Remesh(#[from] RemeshError),
    #[error("volume {volume:.4} of the unit box is below objects.min_volume = {min} (thin or tiny object)")]
    TooSmall { volume: f64, min: f64 },
    #[error("mean thickness {thickness:.4} of the longest edge (2 x volume / area) is below objects.min_thickness = {min}: a sheet, not a solid")]
    TooThin { thickness: f64, min: f64 },
    #[error(transparent)]
    Articulation(#[from] ArticulationError),
    #[error(transparent)]
    Scene(#[from] SceneError),
}

/// The prepare stage: validate, normalize, remesh, check the volume, recentre at the centre of
/// mass; for an articulated object, move its joint into that frame and find the part's faces.
pub fn prepare(
    raw: TriMesh,
    part: Option<PartSource>,
    params: &ObjectParams,
    remesh_params: &RemeshParams,
    deadline: Deadline,
) -> Result<Prepared, ObjectError> {
    let input_faces = raw.faces.len();
    let (mesh, findings) = validate::validate(raw, params.max_input_faces)?;
    let mut notes = Vec::new();
    if findings.degenerate_faces > 0 {
        notes.push(format!("{} zero-area faces (collapsed by the remesh)", findings.degenerate_faces));
    }
    let (unit, similarity) = unit_box(&mesh);
    let remeshed = remesh(&unit, remesh_params, deadline)?;
    if remeshed.pieces_out < remeshed.pieces_in {
        notes.push(format!("kept {} of {} disjoint pieces (dropped the negligible ones)", remeshed.pieces_out, remeshed.pieces_in));
    }
    let (filled, open) = remeshed.holes;
    let holes = |n: usize| if n == 1 { "1 hole".to_string() } else { format!("{n} holes") };
    match remeshed.route {
        Route::Rebuilt if filled > 0 => notes.push(format!(
            "not a closed manifold: {} closed with faired patches ({open} left open: too large, pinched or unpatchable), then rebuilt from a distance field",
            holes(filled)
        )),
        Route::Rebuilt => notes.push("not a closed manifold: rebuilt from a distance field".into()),
        Route::Filled => notes.push(format!("open: {} closed with faired patches, the rest of the surface kept", holes(filled))),
        Route::Kept => {}
    }
    if remeshed.reoriented_faces > 0 {
        notes.push(format!("{} faces wound the wrong way: turned, geometry kept", remeshed.reoriented_faces));
    }
    if remeshed.simplify_tolerance > 0.0 {
        notes.push(format!("simplified with tolerance {:.1e}", remeshed.simplify_tolerance));
    }
    let mass = mass_properties(&remeshed.mesh);
    if !(mass.volume >= params.min_volume) {
        return Err(ObjectError::TooSmall { volume: mass.volume, min: params.min_volume });
    }
    let thickness = 2.0 * mass.volume / remeshed.mesh.surface_area();
    if !(thickness >= params.min_thickness) {
        return Err(ObjectError::TooThin { thickness, min: params.min_thickness });
    }
    let com = mass.center_of_mass;
    let centred = remeshed.mesh.transformed(|p| [p[0] - com[0], p[1] - com[1], p[2] - com[2]]);
    let mass_unit = mass_properties(&centred);
    let mut prepared = Prepared {
        mesh_hash: centred.content_hash(),
        mesh: centred,
        similarity,
        com_unit: com,
        mass_unit,
        route: remeshed.route,
        input_faces,
        notes,
        articulation: None,
    };
    if let Some(part) = part {
        prepared.articulation = Some(articulation(part.joint, &prepared, part.on_part)?);
    }
    Ok(prepared)
}

/// From the prepared (unit, centred) frame back to the frame the source shape is described in.
fn to_shape_frame(p: &Prepared, x: [f64; 3]) -> [f64; 3] {
    let (c, k, com) = (p.similarity.center, p.similarity.factor, p.com_unit);
    [0, 1, 2].map(|i| (x[i] + com[i]) / k + c[i])
}

/// The joint moved into the prepared frame, and the faces of the prepared mesh on the part.
fn articulation(joint: &Joint, p: &Prepared, on_part_source: &dyn Fn([f64; 3]) -> bool) -> Result<Articulation, ArticulationError> {
    let (c, k, com) = (p.similarity.center, p.similarity.factor, p.com_unit);
    let mut joint = joint.clone();
    joint.origin = [0, 1, 2].map(|i| (joint.origin[i] - c[i]) * k - com[i]);
    if joint.kind == JointKind::Prismatic {
        joint.range = joint.range.map(|r| r * k);
    }
    articulated::split(&p.mesh, joint, |x| on_part_source(to_shape_frame(p, x)))
}

/// The inward step in mesh (unit-box) units, one per size of the object: it must hold at every
/// size.
pub fn inward_steps(params: &CloudParams, sizes: &[f64]) -> Vec<f64> {
    sizes.iter().filter(|s| **s > 0.0).map(|s| params.inward_step_m / s).collect()
}

/// The cloud stage: surface samples with inward normals (preferring those where the inward step
/// holds at every one of `sizes`, marking the others), k-means regions and (articulated
/// objects) part ids.
pub fn cloud(prepared: &Prepared, params: &CloudParams, seeds: &ObjectSeeds, sizes: &[f64]) -> Cloud {
    checked_cloud(prepared, params, seeds, sizes, Deadline::none()).expect("no time limit").0
}

/// [`cloud`], and a note when some of its points lie on features too thin for the inward step
/// at its smallest size: they are kept, so that thin walls and rims have points, and marked in
/// [`Cloud::thin`], so that records do not claim the step for them. Gives up once `deadline`
/// has passed.
pub fn checked_cloud(
    prepared: &Prepared,
    params: &CloudParams,
    seeds: &ObjectSeeds,
    sizes: &[f64],
    deadline: Deadline,
) -> Result<(Cloud, Option<String>), TimedOut> {
    let sampled = surface::sample_with_faces(&prepared.mesh, params, seeds.cloud(), &inward_steps(params, sizes), deadline)?;
    let thin = sampled.thin.iter().filter(|&&t| t == 1).count();
    let note = (thin > 0).then(|| {
        let smallest = sizes.iter().copied().fold(f64::INFINITY, f64::min);
        format!(
            "too thin for the {:.1} mm inward step at its smallest size ({smallest:.3} m) at {thin} of {} points: kept, and marked in thin_points",
            params.inward_step_m * 1e3,
            sampled.cloud.points.len()
        )
    });
    let regions = regions::regions(&sampled.cloud.points, &sampled.cloud.normals, params.regions, seeds.regions());
    let part_ids = match &prepared.articulation {
        Some(a) => sampled.faces.iter().map(|&f| u8::from(a.part_faces.binary_search(&(f as u32)).is_ok())).collect(),
        None => Vec::new(),
    };
    deadline.check()?;
    Ok((Cloud { cloud: sampled.cloud, regions, part_ids, thin: sampled.thin }, note))
}

/// The label scene of a prepared object at size `s` (metres): mesh, cloud, mass and inertia
/// scaled (at `density`), and for articulated objects the joint and the points on the moving
/// part.
pub fn label_scene(prepared: &Prepared, cloud: &Cloud, density: f64, s: f64, grid_cell: f64) -> Result<Scene, SceneError> {
    let mesh = prepared.mesh.transformed(|v| v.map(|c| c * s));
    let points: Vec<[f64; 3]> = cloud.cloud.points.iter().map(|p| p.map(|c| c * s)).collect();
    let m = prepared.mass_unit.scaled(s);
    let inertia = m.inertia_unit_density.map(|r| r.map(|x| x * density));
    let mut scene = Scene::new(&mesh, &points, &cloud.cloud.normals, &cloud.regions, m.volume * density, inertia, grid_cell)?;
    if let Some(a) = &prepared.articulation {
        let a = a.scaled(s);
        let joint_inertia = articulated::joint_inertia(&a.joint, &a.part, density);
        scene = scene.with_joint(&cloud.part_ids, a.joint, joint_inertia)?;
    }
    Ok(scene)
}
