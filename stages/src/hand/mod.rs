//! Robot hands: the kinematic tree from a URDF ([`model`]), forward kinematics and Jacobians
//! (`kinematics`), and the sampled geometry the label stage needs: collision points for
//! penetration, spheres for self-collision, and the rest-pose point cloud stored with the data.

pub mod collision;
pub mod geometry;
pub mod ik;
mod kinematics;
pub mod model;
pub mod shapes;
pub mod spec;

use crate::mesh::{TriMesh, Vec3};
use crate::params::ParamError;
use crate::regions::kmeans;
use crate::seed;
use crate::surface::{self, CloudParams, PointCloud};
use model::{Kinematics, ModelError};
use nalgebra::{Isometry3, Point3, Unit, Vector3};
use rand::Rng;
use spec::HandSpec;

/// One geometry element of a link, already placed in the link frame (URDF origin applied).
#[derive(Clone, Debug)]
pub struct LinkMesh {
    /// The link's name.
    pub link: String,
    /// The mesh in the link frame.
    pub mesh: TriMesh,
}

/// One URDF collision element as an exact solid, with its `<origin>` in the link frame.
#[derive(Clone, Debug)]
pub(crate) struct LinkSolid {
    pub link: String,
    pub origin: Isometry3<f64>,
    pub solid: collision::Solid,
}

#[derive(Clone, Debug, Default)]
/// A hand's geometry from its URDF: visual and collision meshes per link and the exact collision solids.
pub struct HandGeometry {
    /// Visual meshes (the rest cloud is sampled from them).
    pub visual: Vec<LinkMesh>,
    /// Collision meshes (collision samples and probes are drawn on them).
    pub collision: Vec<LinkMesh>,
    /// The collision elements again, exactly: what penetration and self-collision are judged on.
    pub(crate) solids: Vec<LinkSolid>,
}

#[derive(Clone, Debug)]
/// A fingertip's contact sphere on its link.
pub struct Tip {
    /// The link carrying it.
    pub link: usize,
    /// Sphere centre in the link frame.
    pub offset: Point3<f64>,
    /// Sphere radius (0: a point contact).
    pub radius: f64,
    /// Pad pushing direction (link frame) and the cosine of the allowed cone around it.
    pub pad: Option<(Unit<Vector3<f64>>, f64)>,
}

/// Collision samples of one link inside a small sphere (link frame).
#[derive(Clone, Debug)]
pub(crate) struct SampleCell {
    pub centre: Point3<f64>,
    pub radius: f64,
    pub points: Vec<Point3<f64>>,
}

/// Edge of the cubes a link's samples are grouped by (m): a few samples each at the default
/// spacing of 4-5 mm.
const SAMPLE_CELL: f64 = 0.008;

fn sample_cells(points: &[Point3<f64>]) -> Vec<SampleCell> {
    let key = |p: &Point3<f64>| [p.x, p.y, p.z].map(|x| (x / SAMPLE_CELL).floor() as i64);
    let mut by_cell: std::collections::BTreeMap<[i64; 3], Vec<Point3<f64>>> = Default::default();
    for p in points {
        by_cell.entry(key(p)).or_default().push(*p);
    }
    by_cell
        .into_values()
        .map(|points| {
            let centre = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64);
            let radius = points.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max);
            SampleCell { centre, radius, points }
        })
        .collect()
}

#[derive(Clone, Debug)]
/// A self-collision sphere on a link (refinement keeps finger spheres apart).
pub struct Sphere {
    /// The link it moves with.
    pub link: usize,
    /// Centre in the link frame.
    pub center: Point3<f64>,
    /// Radius.
    pub radius: f64,
}

/// Fingertips that share actuated variables (a parallel gripper's two fingers) move together
/// and are solved together.
#[derive(Clone, Debug)]
pub struct Group {
    /// The fingertips of the group.
    pub tips: Vec<usize>,
    /// The actuated variables that move them.
    pub vars: Vec<usize>,
}

#[derive(Clone, Debug)]
/// A robot hand ready for labelling: kinematics, fingertips, rest pose, collision geometry and its rest-pose cloud.
pub struct HandModel {
    /// The hand's name (from its config).
    pub name: String,
    /// Seed of everything random about this hand (the caller derives it from the hand's
    /// content); label generation draws the hand's reachable configurations from it too.
    pub seed: u64,
    /// The kinematic tree.
    pub kin: Kinematics,
    /// Index of the palm link.
    pub palm: usize,
    /// Maps the URDF root frame to the palm frame.
    palm_from_root: Isometry3<f64>,
    /// Direction the palm faces, palm frame.
    pub approach: Unit<Vector3<f64>>,
    /// The fingertips, in config order.
    pub tips: Vec<Tip>,
    /// Range the palm backs off from the surface along its normal (m).
    pub backoff: [f64; 2],
    pub(crate) palm_sampling: spec::PalmSampling,
    /// Rest pose: one value per actuated variable.
    pub rest: Vec<f64>,
    /// Collision samples per link, link frame.
    pub link_points: Vec<Vec<Point3<f64>>>,
    /// A sphere around each link's samples (centre in the link frame, radius), so whole links
    /// far from the object skip their point checks.
    pub(crate) link_bounds: Vec<Option<(Point3<f64>, f64)>>,
    /// The same samples grouped into small cells per link, so a cell clear of the object is
    /// passed over with one distance query.
    pub(crate) link_cells: Vec<Vec<SampleCell>>,
    /// Self-collision spheres.
    pub spheres: Vec<Sphere>,
    /// Sphere pairs checked for self-collision: links of different finger groups that do not
    /// already overlap at rest.
    pub(crate) sphere_pairs: Vec<(usize, usize)>,
    /// Fingertip groups that share actuated variables (solved together).
    pub groups: Vec<Group>,
    /// Exact link geometry and the allowed-collision matrix: the judge of self-collision.
    pub exact: collision::LinkCollision,
    /// What looks wrong in the config or the URDF without making the hand unusable (each names
    /// its key or links): `contactforge hand` and `run` print them.
    pub warnings: Vec<String>,
    /// Rest-pose point cloud in the palm frame, normals pointing out of the hand.
    pub cloud: PointCloud,
}

/// Deepest overlap of two links (outside the allowed-collision matrix) a finished grasp may have
/// (m): the same 1 mm the hand-object penetration check allows.
pub const SELF_COLLISION_TOLERANCE: f64 = 1e-3;

/// A hand config and URDF that cannot make a hand model; each case says what and where.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Debug, thiserror::Error)]
pub enum HandError {
    /// A config value that does not fit the URDF or cannot be used: its key and why.
    #[error(transparent)]
    Config(#[from] ParamError),
    /// The URDF is not a kinematic tree this model supports.
    #[error(transparent)]
    Urdf(#[from] ModelError),
    /// A collision element has no exact shape.
    #[error(transparent)]
    Collision(#[from] collision::CollisionError),
    /// Geometry is attached to a link the kinematic tree does not have.
    #[error("geometry for unknown link `{0}`")]
    UnknownLink(String),
    /// Neither visual nor collision geometry: nothing to sample a cloud or collisions from.
    #[error("the hand has no visual or collision geometry")]
    NoGeometry,
}

/// The per-link collision samples and what is derived from them (bounds, cells, spheres).
struct LinkSamples {
    points: Vec<Vec<Point3<f64>>>,
    bounds: Vec<Option<(Point3<f64>, f64)>>,
    cells: Vec<Vec<SampleCell>>,
    spheres: Vec<Sphere>,
}

impl HandModel {
    /// The hand model of a checked config on its URDF and loaded geometry. Everything random
    /// about the hand (probes, collision samples, spheres, the allowed-collision matrix, the
    /// rest cloud) derives from `seed_value`.
    pub fn build(spec: &HandSpec, robot: urdf_rs::Robot, geometry: &HandGeometry, seed_value: u64) -> Result<HandModel, HandError> {
        spec.check()?;
        let kin = Kinematics::from_urdf(&with_couplings(spec, robot)?)?;
        let palm = find_link(&kin, &spec.palm_link, "palm_link")?;
        if !kin.variables_of(palm).is_empty() {
            return Err(ParamError::new(
                "palm_link",
                format!("link `{}` moves with the joints; the palm must be fixed to the URDF root", spec.palm_link),
            )
            .into());
        }
        let tips = fingertips(spec, &kin)?;
        let mut warnings = Vec::new();
        let rest = rest_pose(spec, &kin, &mut warnings)?;
        let palm_from_root = kin.link_poses(&rest)[palm].inverse();
        let exact = exact_geometry(spec, &kin, geometry, &rest, seed_value)?;
        let samples = link_samples(spec, &kin, geometry, seed_value)?;
        let mut hand = HandModel {
            name: spec.name.clone(),
            seed: seed_value,
            palm,
            palm_from_root,
            approach: Unit::new_normalize(Vector3::from(spec.approach)),
            tips,
            backoff: spec.backoff,
            palm_sampling: spec.palm_sampling,
            rest,
            link_points: samples.points,
            link_bounds: samples.bounds,
            link_cells: samples.cells,
            spheres: samples.spheres,
            sphere_pairs: Vec::new(),
            groups: Vec::new(),
            exact,
            warnings: Vec::new(),
            cloud: PointCloud { points: Vec::new(), normals: Vec::new() },
            kin,
        };
        hand.groups = hand.coupled_groups();
        warnings.extend(hand.geometry_warnings(geometry));
        hand.warnings = warnings;
        hand.sphere_pairs = hand.movable_sphere_pairs();
        hand.cloud = hand.rest_cloud(geometry)?;
        Ok(hand)
    }

    /// The rest-pose cloud, from the visual meshes (collision ones where a hand has none), with
    /// normals pointing out of the hand.
    fn rest_cloud(&self, geometry: &HandGeometry) -> Result<PointCloud, HandError> {
        let source = if geometry.visual.is_empty() { &geometry.collision } else { &geometry.visual };
        let poses = self.poses(&self.rest);
        let mut merged = TriMesh::default();
        for m in source {
            let pose = poses[link_index(&self.kin, m)?];
            let base = merged.vertices.len() as u32;
            merged.vertices.extend(m.mesh.vertices.iter().map(|v| {
                let p = pose * Point3::from(*v);
                [p.x, p.y, p.z]
            }));
            merged.faces.extend(m.mesh.faces.iter().map(|f| f.map(|i| i + base)));
        }
        if merged.faces.is_empty() {
            return Err(HandError::NoGeometry);
        }
        let mut cloud = surface::sample(&merged, &CloudParams::default(), seed::derive(self.seed, &["hand", &self.name, "cloud"]));
        for n in &mut cloud.normals {
            *n = n.map(|c| -c);
        }
        Ok(cloud)
    }

    /// Link poses in the palm frame.
    pub fn poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut p = self.kin.link_poses(q);
        for x in &mut p {
            *x = self.palm_from_root * *x;
        }
        p
    }

    /// Centre of fingertip `tip`'s contact sphere at link poses `poses`.
    pub fn tip_position(&self, poses: &[Isometry3<f64>], tip: usize) -> Point3<f64> {
        poses[self.tips[tip].link] * self.tips[tip].offset
    }

    /// Does any link pair outside the allowed-collision matrix overlap by more than
    /// [`SELF_COLLISION_TOLERANCE`] at `poses`? Judged on the exact URDF collision geometry.
    pub fn self_collides(&self, poses: &[Isometry3<f64>]) -> bool {
        self.exact.collides(poses, None, SELF_COLLISION_TOLERANCE)
    }

    fn movable_sphere_pairs(&self) -> Vec<(usize, usize)> {
        let vars: Vec<Vec<usize>> = (0..self.kin.links.len()).map(|l| self.kin.variables_of(l)).collect();
        let adjacent = |a: usize, b: usize| {
            let parent = |l: usize| self.kin.links[l].parent_joint.map(|j| self.kin.joints[j].parent);
            parent(a) == Some(b) || parent(b) == Some(a)
        };
        // Which finger group moves each link (none for the palm and what is fixed to it).
        let group_of: Vec<Option<usize>> =
            (0..self.kin.links.len()).map(|l| self.groups.iter().position(|g| vars[l].iter().any(|v| g.vars.contains(v)))).collect();
        let rest = self.poses(&self.rest);
        let mid = self.poses(&self.kin.mid_pose());
        let overlap = |poses: &[Isometry3<f64>], a: &Sphere, b: &Sphere| {
            (poses[a.link] * a.center - poses[b.link] * b.center).norm() < a.radius + b.radius
        };
        let mut pairs = Vec::new();
        for i in 0..self.spheres.len() {
            for j in i + 1..self.spheres.len() {
                let (a, b) = (&self.spheres[i], &self.spheres[j]);
                // Fingers against fingers: the palm's spheres are too coarse for flat palms, and
                // links of one finger move as a chain whose neighbours always touch.
                let (ga, gb) = (group_of[a.link], group_of[b.link]);
                if ga.is_none() || gb.is_none() || ga == gb || adjacent(a.link, b.link) {
                    continue;
                }
                if overlap(&rest, a, b) || overlap(&mid, a, b) {
                    continue;
                }
                pairs.push((i, j));
            }
        }
        pairs
    }

    /// Approach axis pointing away from the fingers, links overlapping at rest, collision
    /// geometry whose extents disagree with the visual geometry.
    fn geometry_warnings(&self, geometry: &HandGeometry) -> Vec<String> {
        let mut out = Vec::new();
        let poses = self.poses(&self.rest);
        let tips: Vector3<f64> =
            (0..self.tips.len()).map(|i| self.tip_position(&poses, i).coords).sum::<Vector3<f64>>() / self.tips.len() as f64;
        if tips.norm() > 1e-9 && self.approach.dot(&tips.normalize()) < 0.0 {
            out.push(format!(
                "at `approach`: points away from the fingertips (their mean at rest is at ({:+.3}, {:+.3}, {:+.3}) m in the palm frame); palms would face away from the object",
                tips.x, tips.y, tips.z
            ));
        }
        for (a, b, depth) in self.exact.overlapping_non_adjacent(&poses, 1e-3) {
            out.push(format!("links `{}` and `{}` overlap by {:.1} mm at the rest pose, so they are never checked against each other: check their collision geometry", self.kin.links[a].name, self.kin.links[b].name, depth * 1e3));
        }
        // Per link, per axis: the collision geometry's extent against the visual geometry's.
        let extent = |meshes: &[LinkMesh], link: &str| -> Option<Vector3<f64>> {
            let mut lo = Vector3::repeat(f64::INFINITY);
            let mut hi = Vector3::repeat(f64::NEG_INFINITY);
            for m in meshes.iter().filter(|m| m.link == link) {
                for v in &m.mesh.vertices {
                    lo = lo.inf(&Vector3::from(*v));
                    hi = hi.sup(&Vector3::from(*v));
                }
            }
            lo.x.is_finite().then(|| hi - lo)
        };
        for link in &self.kin.links {
            let (Some(c), Some(v)) = (extent(&geometry.collision, &link.name), extent(&geometry.visual, &link.name)) else { continue };
            for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                let (ck, vk) = (c[k], v[k]);
                if vk > 1e-4 && (ck - vk).abs() > 0.2 * vk {
                    out.push(format!(
                        "link `{}`: its collision geometry spans {:.1} mm along {axis} where its visual geometry spans {:.1} mm (more than 20 % apart: swapped box axes or a wrong scale?)",
                        link.name,
                        ck * 1e3,
                        vk * 1e3
                    ));
                }
            }
        }
        out
    }

    fn coupled_groups(&self) -> Vec<Group> {
        let tip_vars: Vec<Vec<usize>> = self.tips.iter().map(|t| self.kin.variables_of(t.link)).collect();
        let mut groups: Vec<Group> = Vec::new();
        for (t, vars) in tip_vars.iter().enumerate() {
            let touching: Vec<usize> = (0..groups.len()).filter(|&g| groups[g].vars.iter().any(|v| vars.contains(v))).collect();
            let mut merged = Group { tips: vec![t], vars: vars.clone() };
            for &g in touching.iter().rev() {
                let old = groups.remove(g);
                merged.tips.extend(old.tips);
                merged.vars.extend(old.vars);
            }
            merged.tips.sort();
            merged.vars.sort();
            merged.vars.dedup();
            groups.push(merged);
        }
        groups.sort_by_key(|g| g.tips[0]);
        groups
    }
}

/// Spacing of the probe points one link element is checked against another with (m).
const PROBE_SPACING: f64 = 1.5e-3;

/// An element's surface as probe points in its own frame: every vertex of its mesh (link frame,
/// `origin` undone) and samples about [`PROBE_SPACING`] apart.
fn element_probes(mesh: &TriMesh, origin: &Isometry3<f64>, seed_value: u64) -> Vec<Vec3> {
    let to_element = origin.inverse();
    let count = ((mesh.surface_area() / (PROBE_SPACING * PROBE_SPACING)) as usize).clamp(64, 6000);
    let samples = surface::sample(mesh, &CloudParams { points: count, oversampling: 2, regions: 1, inward_step_m: 0.0 }, seed_value);
    mesh.vertices
        .iter()
        .chain(&samples.points)
        .map(|v| {
            let p = to_element * Point3::from(*v);
            [p.x, p.y, p.z]
        })
        .collect()
}

/// The URDF with the config's couplings written in as mimic joints.
fn with_couplings(spec: &HandSpec, mut robot: urdf_rs::Robot) -> Result<urdf_rs::Robot, HandError> {
    for c in &spec.couplings {
        let joint = robot
            .joints
            .iter_mut()
            .find(|j| j.name == c.joint)
            .ok_or_else(|| ParamError::new("couplings", format!("joint `{}` is not in the URDF", c.joint)))?;
        joint.mimic = Some(urdf_rs::Mimic { joint: c.follows.clone(), multiplier: Some(c.multiplier), offset: Some(c.offset) });
    }
    Ok(robot)
}

fn find_link(kin: &Kinematics, name: &str, key: &str) -> Result<usize, HandError> {
    Ok(kin.link(name).ok_or_else(|| ParamError::new(key, format!("link `{name}` is not in the URDF")))?)
}

/// The config's fingertips on their links; each must move with some joint.
fn fingertips(spec: &HandSpec, kin: &Kinematics) -> Result<Vec<Tip>, HandError> {
    let mut tips = Vec::new();
    for (i, t) in spec.fingertips.iter().enumerate() {
        let pad = match t.normal {
            Some(n) => Some((
                Unit::try_new(Vector3::from(n), 1e-9)
                    .ok_or_else(|| ParamError::new(&format!("fingertips[{i}].normal"), "must be a non-zero direction"))?,
                t.normal_cone_deg.to_radians().cos(),
            )),
            None => None,
        };
        let link = find_link(kin, &t.link, &format!("fingertips[{i}].link"))?;
        tips.push(Tip { link, offset: Point3::from(t.offset), radius: t.radius, pad });
    }
    for (i, t) in tips.iter().enumerate() {
        if kin.variables_of(t.link).is_empty() {
            let why = format!("link `{}` does not move with any joint", kin.links[t.link].name);
            return Err(ParamError::new(&format!("fingertips[{i}]"), why).into());
        }
    }
    Ok(tips)
}

/// The config's rest pose, clamped to the joint limits; a joint it leaves out rests mid-range.
/// Clamped and missing values are warnings, unknown joints and non-finite values errors.
fn rest_pose(spec: &HandSpec, kin: &Kinematics, warnings: &mut Vec<String>) -> Result<Vec<f64>, HandError> {
    let mut rest = kin.mid_pose();
    for (name, value) in &spec.rest {
        let key = format!("rest.{name}");
        let v =
            kin.variables.iter().position(|v| &v.name == name).ok_or_else(|| ParamError::new(&key, "not an actuated joint of the URDF"))?;
        let var = &kin.variables[v];
        if !value.is_finite() {
            return Err(ParamError::new(&key, format!("must be finite (got {value})")).into());
        }
        if *value < var.lower || *value > var.upper {
            warnings.push(format!(
                "at `{key}`: {value} is outside the joint's limits [{}, {}]; clamped to {}",
                var.lower,
                var.upper,
                value.clamp(var.lower, var.upper)
            ));
        }
        rest[v] = *value;
    }
    for (v, var) in kin.variables.iter().enumerate() {
        if !spec.rest.contains_key(&var.name) {
            warnings.push(format!("at `rest`: joint `{}` has no rest value; it rests mid-range at {:.3}", var.name, rest[v]));
        }
    }
    kin.clamp(&mut rest);
    Ok(rest)
}

/// The exact collision shapes of every URDF collision element and the allowed-collision matrix.
fn exact_geometry(
    spec: &HandSpec,
    kin: &Kinematics,
    geometry: &HandGeometry,
    rest: &[f64],
    seed_value: u64,
) -> Result<collision::LinkCollision, HandError> {
    // `solids` and `collision` come from the same URDF elements, in the same order.
    let mut elements = Vec::new();
    for (i, (s, m)) in geometry.solids.iter().zip(&geometry.collision).enumerate() {
        let link = kin.link(&s.link).ok_or_else(|| HandError::UnknownLink(s.link.clone()))?;
        let probes = element_probes(&m.mesh, &s.origin, seed::derive(seed_value, &["hand", &spec.name, "probes", &i.to_string()]));
        elements.push(collision::Element { link, origin: s.origin, solid: s.solid.clone(), probes });
    }
    Ok(collision::LinkCollision::new(kin, elements, rest, seed::derive(seed_value, &["hand", &spec.name, "matrix"]))?)
}

/// Collision samples on every link (about `collision_points` in all, by area, at least 8 per
/// element), their bounding spheres and cells, and the self-collision spheres fitted to them.
fn link_samples(spec: &HandSpec, kin: &Kinematics, geometry: &HandGeometry, seed_value: u64) -> Result<LinkSamples, HandError> {
    let mut rng = seed::rng(seed::derive(seed_value, &["hand", &spec.name, "collision"]));
    let areas: Vec<f64> = geometry.collision.iter().map(|m| m.mesh.surface_area()).collect();
    let total_area: f64 = areas.iter().sum();
    let mut points = vec![Vec::new(); kin.links.len()];
    for (m, area) in geometry.collision.iter().zip(&areas) {
        let count = ((spec.collision_points as f64 * area / total_area.max(1e-300)).round() as usize).max(8);
        let params = CloudParams { points: count, oversampling: 4, regions: 1, inward_step_m: 0.0 };
        let cloud = surface::sample(&m.mesh, &params, rng.random());
        points[link_index(kin, m)?].extend(cloud.points.iter().map(|p| Point3::from(*p)));
    }
    let spheres = fit_spheres(&points, spec.spheres_per_link, rng.random());
    let bounds = points
        .iter()
        .map(|pts: &Vec<Point3<f64>>| {
            if pts.is_empty() {
                return None;
            }
            let c = Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64);
            Some((c, pts.iter().map(|p| (p - c).norm()).fold(0.0, f64::max)))
        })
        .collect();
    let cells = points.iter().map(|pts| sample_cells(pts)).collect();
    Ok(LinkSamples { points, bounds, cells, spheres })
}

fn link_index(kin: &Kinematics, m: &LinkMesh) -> Result<usize, HandError> {
    kin.link(&m.link).ok_or_else(|| HandError::UnknownLink(m.link.clone()))
}

/// `per_link` spheres per link from its collision samples: k-means centres, radius the mean
/// distance of the cluster's samples (about the half-thickness of the link there).
fn fit_spheres(link_points: &[Vec<Point3<f64>>], per_link: usize, seed_value: u64) -> Vec<Sphere> {
    let mut spheres = Vec::new();
    for (link, pts) in link_points.iter().enumerate() {
        if pts.len() < 4 || per_link == 0 {
            continue;
        }
        let raw: Vec<Vec3> = pts.iter().map(|p| [p.x, p.y, p.z]).collect();
        let k = per_link.min(raw.len() / 4).max(1);
        let labels = kmeans(&raw, k, seed::derive(seed_value, &[&link.to_string()]));
        for c in 0..k {
            let members: Vec<&Point3<f64>> = pts.iter().zip(&labels).filter(|(_, &l)| l as usize == c).map(|(p, _)| p).collect();
            if members.is_empty() {
                continue;
            }
            let center = Point3::from(members.iter().map(|p| p.coords).sum::<Vector3<f64>>() / members.len() as f64);
            let radius = members.iter().map(|p| (*p - center).norm()).sum::<f64>() / members.len() as f64;
            spheres.push(Sphere { link, center, radius });
        }
    }
    spheres
}
