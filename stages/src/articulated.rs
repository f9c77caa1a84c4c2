//! Articulated objects with one joint (a lid, a drawer, a door): a fixed base and a moving
//! part, both closed shapes with a gap between them, and the joint-space label of DESIGN.md
//! section 2: the wrench the fingers apply to the part, projected on the joint
//! (P^J = [(o x a)^T, a^T] for a revolute joint through o along a; [a^T, 0] for a prismatic
//! one), and the joint displacement it produces over dt.

use crate::mass::MassProperties;
use crate::procedural::Shape;
use nalgebra::{Matrix3, Point3, Rotation3, Unit, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// How a joint moves its part.
pub enum JointKind {
    /// About the axis (angle in radians).
    Revolute,
    /// Along the axis (displacement in length units).
    Prismatic,
}

impl JointKind {
    /// The kind as recipes and shard metadata write it.
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Prismatic => "prismatic",
        }
    }
}

/// One joint: the part moves about (revolute) or along (prismatic) `axis` through `origin`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Unit direction of the joint axis.
    pub axis: [f64; 3],
    /// A point on the axis.
    pub origin: [f64; 3],
    /// Joint range (rad, or length units of the frame for prismatic joints).
    pub range: [f64; 2],
}

/// A procedural articulated object, in the same frame as [`Shape`] (inside [-0.5, 0.5]^3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArticulatedShape {
    /// The fixed body.
    pub base: Shape,
    /// The moving part.
    pub part: Shape,
    /// The joint between them.
    pub joint: Joint,
}

impl ArticulatedShape {
    /// The whole object, for meshing: base and part stay separate pieces (there is a gap).
    pub fn union(&self) -> Shape {
        Shape::Union { shapes: vec![self.base.clone(), self.part.clone()] }
    }

    /// Is `p` (shape frame) on the moving part rather than the base?
    pub fn on_part(&self, p: [f64; 3]) -> bool {
        self.part.sdf(p) < self.base.sdf(p)
    }
}

fn translated(offset: [f64; 3], shape: Shape) -> Shape {
    Shape::Translated { offset, shape: Box::new(shape) }
}

fn cuboid(half: [f64; 3]) -> Shape {
    Shape::Box { half, rounding: 0.0 }
}

/// The built-in family: a box with a hinged lid, a cabinet with a drawer, a door in a frame.
pub fn family_member(i: usize, rng: &mut impl Rng) -> (String, ArticulatedShape) {
    let mut u = |lo: f64, hi: f64| rng.random_range(lo..hi);
    let gap = 0.04;
    let (kind, shape) = match i % 3 {
        0 => {
            // Box body below, a lid above it hinged along its back edge (y = -w).
            let (w, h, t) = (u(0.3, 0.45), u(0.15, 0.3), u(0.05, 0.08));
            let top = -0.5 + 2.0 * h;
            let base = translated([0.0, 0.0, -0.5 + h], cuboid([0.5, w, h]));
            let part = translated([0.0, 0.0, top + gap + t], cuboid([0.5, w, t]));
            let joint = Joint { kind: JointKind::Revolute, axis: [1.0, 0.0, 0.0], origin: [0.0, -w, top + gap / 2.0], range: [0.0, 1.9] };
            ("lidbox", ArticulatedShape { base, part, joint })
        }
        1 => {
            // A cabinet open at +x with a drawer in it that slides along x and sticks out of
            // the front by a tenth, where a hand can take it.
            let (hy, hz, wall) = (u(0.3, 0.45), u(0.2, 0.35), u(0.05, 0.07));
            let base = Shape::Difference {
                base: Box::new(translated([-0.05, 0.0, 0.0], cuboid([0.45, hy, hz]))),
                cut: Box::new(translated([wall, 0.0, 0.0], cuboid([0.5, hy - wall, hz - wall]))),
            };
            let part = translated([(wall + gap) / 2.0, 0.0, 0.0], cuboid([(1.0 - wall - gap) / 2.0, hy - wall - gap, hz - wall - gap]));
            let joint = Joint { kind: JointKind::Prismatic, axis: [1.0, 0.0, 0.0], origin: [0.0, 0.0, 0.0], range: [0.0, 0.6] };
            ("drawer", ArticulatedShape { base, part, joint })
        }
        _ => {
            // A door slab next to a post, hinged on the post side about z.
            let (post, thick, hz) = (u(0.08, 0.12), u(0.06, 0.1), 0.5);
            let base = translated([-0.5 + post, 0.0, 0.0], cuboid([post, post, hz]));
            let left = -0.5 + 2.0 * post + gap;
            let part = translated([(left + 0.5) / 2.0, 0.0, 0.0], cuboid([(0.5 - left) / 2.0, thick, hz - 0.02]));
            let joint =
                Joint { kind: JointKind::Revolute, axis: [0.0, 0.0, 1.0], origin: [left - gap / 2.0, 0.0, 0.0], range: [-1.6, 1.6] };
            ("door", ArticulatedShape { base, part, joint })
        }
    };
    (format!("{kind}-{i:03}"), shape)
}

/// The joint of a prepared object, in its frame (metres at a given scale, or unit frame), with
/// the moving part's mass properties there.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Articulation {
    /// The joint, in this frame.
    pub joint: Joint,
    /// Mass properties of the moving part alone, in this frame.
    pub part: MassProperties,
    /// Faces of the object mesh that belong to the moving part (sorted).
    pub(crate) part_faces: Vec<u32>,
}

impl Articulation {
    /// The same joint after scaling the object by `s` (density 1 per unit volume).
    pub fn scaled(&self, s: f64) -> Articulation {
        let mut joint = self.joint.clone();
        joint.origin = joint.origin.map(|c| c * s);
        if joint.kind == JointKind::Prismatic {
            joint.range = joint.range.map(|c| c * s);
        }
        Articulation { joint, part: self.part.scaled(s), part_faces: self.part_faces.clone() }
    }
}

/// P^J: maps a wrench [f; tau] about the origin to the generalized force on the joint.
pub fn projection(joint: &Joint) -> [f64; 6] {
    let a = Vector3::from(joint.axis).normalize();
    match joint.kind {
        JointKind::Revolute => {
            let oa = Vector3::from(joint.origin).cross(&a);
            [oa.x, oa.y, oa.z, a.x, a.y, a.z]
        }
        JointKind::Prismatic => [a.x, a.y, a.z, 0.0, 0.0, 0.0],
    }
}

/// Inertia the joint sees: the part's moment about the axis (revolute) or its mass
/// (prismatic), for mass properties at `density`.
pub fn joint_inertia(joint: &Joint, part: &MassProperties, density: f64) -> f64 {
    let m = part.volume * density;
    match joint.kind {
        JointKind::Prismatic => m,
        JointKind::Revolute => {
            let a = Vector3::from(joint.axis).normalize();
            let ic = Matrix3::from_fn(|r, c| part.inertia_unit_density[r][c] * density);
            let r = Vector3::from(part.center_of_mass) - Vector3::from(joint.origin);
            let about = ic + (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * m;
            (a.transpose() * about * a)[0]
        }
    }
}

/// Joint displacement from rest under a constant generalized force over `dt`.
pub fn displacement(effort: f64, inertia: f64, dt: f64) -> f64 {
    effort * dt * dt / (2.0 * inertia)
}

/// The part's rigid motion for joint displacement `dq`, as (translation, rotation vector) with
/// p' = R p + t.
pub(crate) fn part_motion(joint: &Joint, dq: f64) -> (Vector3<f64>, Vector3<f64>) {
    let a = Unit::new_normalize(Vector3::from(joint.axis));
    match joint.kind {
        JointKind::Prismatic => (a.into_inner() * dq, Vector3::zeros()),
        JointKind::Revolute => {
            let r = Rotation3::from_axis_angle(&a, dq);
            let o = Point3::from(joint.origin);
            ((o - r * o), a.into_inner() * dq)
        }
    }
}

/// Tells base from part by which of the two original meshes a point is closer to (for
/// objects given as meshes, whose remeshed surface no longer says which piece is which).
pub struct MeshParts {
    base: parry3d::shape::TriMesh,
    part: parry3d::shape::TriMesh,
}

/// Why an articulated object cannot be split into its base and moving part.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ArticulationError {
    #[error("{what} mesh unusable: {why}")]
    /// The base or part mesh cannot be a parry mesh (`what` says which, `why` the reason).
    Mesh { what: &'static str, why: String },
    #[error("the moving part of the articulated object has no volume (is the gap between it and the base too small to mesh?)")]
    /// Splitting left the moving part without volume.
    NoPartVolume,
    #[error("the articulated object has no base: every face is on the moving part")]
    /// Splitting put every face on the moving part.
    NoBase,
}

impl MeshParts {
    /// The parry meshes of the base and the moving part (for inside tests).
    pub fn new(base: &crate::TriMesh, part: &crate::TriMesh) -> Result<MeshParts, ArticulationError> {
        let convert = |m: &crate::TriMesh, what: &'static str| {
            let v = m.vertices.iter().map(|p| parry3d::math::Vector::new(p[0] as f32, p[1] as f32, p[2] as f32)).collect();
            parry3d::shape::TriMesh::new(v, m.faces.clone()).map_err(|e| ArticulationError::Mesh { what, why: format!("{e:?}") })
        };
        Ok(MeshParts { base: convert(base, "base")?, part: convert(part, "part")? })
    }

    /// Whether `p` lies inside the moving part (and not the base).
    pub fn on_part(&self, p: [f64; 3]) -> bool {
        use parry3d::query::PointQuery;
        let q = parry3d::math::Vector::new(p[0] as f32, p[1] as f32, p[2] as f32);
        self.part.distance_to_local_point(q, false) < self.base.distance_to_local_point(q, false)
    }
}

/// Split `mesh` into the moving part's faces (those `on_part` says so for, judged at the face
/// centroid) and compute the articulation: the part's mass properties in the mesh's frame.
pub fn split(mesh: &crate::TriMesh, joint: Joint, on_part: impl Fn([f64; 3]) -> bool) -> Result<Articulation, ArticulationError> {
    let mut part = crate::TriMesh::default();
    let mut index = std::collections::HashMap::new();
    let mut part_faces = Vec::new();
    for (fi, f) in mesh.faces.iter().enumerate() {
        let centroid = [0, 1, 2].map(|i| f.iter().map(|&v| mesh.vertices[v as usize][i]).sum::<f64>() / 3.0);
        if on_part(centroid) {
            let mapped = f.map(|v| {
                *index.entry(v).or_insert_with(|| {
                    part.vertices.push(mesh.vertices[v as usize]);
                    (part.vertices.len() - 1) as u32
                })
            });
            part.faces.push(mapped);
            part_faces.push(fi as u32);
        }
    }
    let part_mass = crate::mass::mass_properties(&part);
    if !(part_mass.volume > 1e-6) {
        return Err(ArticulationError::NoPartVolume);
    }
    if part_faces.len() == mesh.faces.len() {
        return Err(ArticulationError::NoBase);
    }
    Ok(Articulation { joint, part: part_mass, part_faces })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_gives_the_torque_about_the_hinge() {
        // A force at p about a hinge through o along a: torque a . ((p - o) x f).
        let joint = Joint { kind: JointKind::Revolute, axis: [0.0, 0.0, 1.0], origin: [0.3, -0.1, 0.2], range: [0.0, 1.0] };
        let p = Vector3::new(0.7, 0.4, -0.1);
        let f = Vector3::new(-0.2, 0.9, 0.3);
        let tau = p.cross(&f);
        let w = [f.x, f.y, f.z, tau.x, tau.y, tau.z];
        let pj = projection(&joint);
        let effort: f64 = pj.iter().zip(&w).map(|(a, b)| a * b).sum();
        let direct = Vector3::z().dot(&(p - Vector3::from(joint.origin)).cross(&f));
        assert!((effort - direct).abs() < 1e-12);
    }

    #[test]
    fn revolute_motion_keeps_the_hinge_fixed() {
        let joint = Joint { kind: JointKind::Revolute, axis: [1.0, 0.0, 0.0], origin: [0.0, -0.3, 0.1], range: [0.0, 1.0] };
        let (t, rv) = part_motion(&joint, 0.4);
        let r = Rotation3::new(rv);
        let o = Point3::from(joint.origin);
        assert!(((r * o + t) - o).norm() < 1e-12);
    }
}
