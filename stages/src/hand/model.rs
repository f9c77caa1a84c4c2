//! The kinematic tree of a hand, built from a parsed URDF: links, joints in parent-before-child
//! order, and the actuated variables (mimic joints resolved onto the joint they follow).

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::HashMap;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
/// How a joint moves its child link.
pub enum JointKind {
    /// Does not move.
    Fixed,
    /// Turns about its axis.
    Revolute,
    /// Slides along its axis.
    Prismatic,
}

/// How a joint follows an actuated variable: `angle = multiplier * q[var] + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drive {
    /// The actuated variable it follows.
    pub var: usize,
    /// Factor on the variable.
    pub multiplier: f64,
    /// Offset added after the factor.
    pub offset: f64,
}

#[derive(Clone, Debug)]
/// One joint of the tree, placed in its parent link.
pub struct Joint {
    /// The URDF joint name.
    pub name: String,
    /// Fixed, revolute or prismatic.
    pub kind: JointKind,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Child joint frame in the parent link frame at zero displacement.
    pub origin: Isometry3<f64>,
    /// Motion axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// The variable that drives it (`None` for fixed joints).
    pub drive: Option<Drive>,
}

#[derive(Clone, Debug)]
/// One actuated variable (a URDF joint that moves and mimics no other).
pub struct Variable {
    /// Name of the URDF joint that owns the variable.
    pub name: String,
    /// Lower limit (rad or m).
    pub lower: f64,
    /// Upper limit (rad or m).
    pub upper: f64,
}

#[derive(Clone, Debug)]
/// One link of the tree.
pub struct Link {
    /// The URDF link name.
    pub name: String,
    /// Index of the joint whose child this link is; `None` for the root.
    pub(crate) parent_joint: Option<usize>,
}

#[derive(Clone, Debug)]
/// A kinematic tree: links, joints in parent-before-child order and actuated variables.
pub struct Kinematics {
    /// The URDF robot name.
    pub name: String,
    /// Every link, in URDF order.
    pub links: Vec<Link>,
    /// Topological order: a joint's parent link is placed by an earlier joint (or is the root).
    pub joints: Vec<Joint>,
    /// The actuated variables, in URDF declaration order.
    pub variables: Vec<Variable>,
}

/// A URDF that cannot become a kinematic tree; each case names the link or joint at fault.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("the URDF has no links")]
    NoLinks,
    #[error("link `{0}` is defined twice")]
    DuplicateLink(String),
    #[error("joint `{joint}` names {role} link `{link}`, which does not exist")]
    MissingLink { joint: String, role: &'static str, link: String },
    #[error("joint `{joint}` connects link `{link}` to itself")]
    SelfLoop { joint: String, link: String },
    #[error("link `{link}` has two parent joints (`{first}` and `{second}`); the links must form a tree")]
    TwoParents { link: String, first: String, second: String },
    #[error("joint `{joint}` has a non-finite {what}")]
    NonFinite { joint: String, what: &'static str },
    #[error("joint `{joint}` has type {kind}, which is not supported (use fixed, revolute, continuous or prismatic)")]
    UnsupportedType { joint: String, kind: String },
    #[error("the joints form a cycle ({0}): the links must form a tree")]
    Cycle(String),
    #[error("the links do not form one tree: {count} roots ({names})")]
    ManyRoots { count: usize, names: String },
    #[error("joint `{joint}` closes a cycle: link `{link}` cannot be reached from the root `{root}`")]
    Unreachable { joint: String, link: String, root: String },
    #[error("joint `{joint}` needs finite limits with lower <= upper (got {lower} .. {upper})")]
    Limits { joint: String, lower: f64, upper: f64 },
    #[error("joint `{0}` has a zero axis")]
    ZeroAxis(String),
    #[error("joint `{joint}` mimics `{leader}`, which does not exist")]
    MissingLeader { joint: String, leader: String },
    #[error("joint `{joint}` mimics fixed joint `{leader}`")]
    FixedLeader { joint: String, leader: String },
    #[error("joint `{0}` is part of a mimic cycle")]
    MimicCycle(String),
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The transform of a URDF origin (`xyz`, then fixed-axis roll, pitch, yaw).
pub fn pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
}

/// Limits used for continuous joints, which have none: one full turn.
const CONTINUOUS_RANGE: f64 = std::f64::consts::PI;

/// A URDF's links by name and the joint above each link, checked joint by joint.
struct Topology<'a> {
    robot: &'a urdf_rs::Robot,
    link_index: HashMap<String, usize>,
    /// The joint whose child each link is (`None` for roots).
    parent_of: Vec<Option<usize>>,
}

impl<'a> Topology<'a> {
    fn of(robot: &'a urdf_rs::Robot) -> Result<Topology<'a>, ModelError> {
        let mut link_index = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if link_index.insert(l.name.clone(), i).is_some() {
                return Err(ModelError::DuplicateLink(l.name.clone()));
            }
        }
        if robot.links.is_empty() {
            return Err(ModelError::NoLinks);
        }
        let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
        for (j, joint) in robot.joints.iter().enumerate() {
            let find = |name: &str, role: &'static str| {
                link_index.get(name).copied().ok_or_else(|| ModelError::MissingLink {
                    joint: joint.name.clone(),
                    role,
                    link: name.to_string(),
                })
            };
            let parent = find(&joint.parent.link, "parent")?;
            let child = find(&joint.child.link, "child")?;
            if parent == child {
                return Err(ModelError::SelfLoop { joint: joint.name.clone(), link: joint.child.link.clone() });
            }
            if let Some(other) = parent_of[child] {
                return Err(ModelError::TwoParents {
                    link: joint.child.link.clone(),
                    first: robot.joints[other].name.clone(),
                    second: joint.name.clone(),
                });
            }
            parent_of[child] = Some(j);
            check_joint(joint)?;
        }
        Ok(Topology { robot, link_index, parent_of })
    }

    fn parent_link(&self, joint: usize) -> usize {
        self.link_index[&self.robot.joints[joint].parent.link]
    }

    fn child_link(&self, joint: usize) -> usize {
        self.link_index[&self.robot.joints[joint].child.link]
    }

    /// The one link without a parent joint.
    fn root(&self) -> Result<usize, ModelError> {
        let roots: Vec<usize> = (0..self.parent_of.len()).filter(|&i| self.parent_of[i].is_none()).collect();
        match roots.as_slice() {
            [r] => Ok(*r),
            [] => Err(ModelError::Cycle(self.some_cycle())),
            many => {
                let names: Vec<&str> = many.iter().map(|&i| self.robot.links[i].name.as_str()).collect();
                Err(ModelError::ManyRoots { count: names.len(), names: names.join(", ") })
            }
        }
    }

    /// The joints of a cycle, when every link has a parent: walking up from any link repeats a
    /// link, and the joints from there back to it close the cycle.
    fn some_cycle(&self) -> String {
        let mut seen = vec![false; self.parent_of.len()];
        let mut l = 0;
        while !seen[l] {
            seen[l] = true;
            l = self.parent_link(self.parent_of[l].unwrap());
        }
        let mut names = Vec::new();
        let start = l;
        loop {
            let j = self.parent_of[l].unwrap();
            names.push(self.robot.joints[j].name.as_str());
            l = self.parent_link(j);
            if l == start {
                break;
            }
        }
        names.join(" <- ")
    }

    /// Joints breadth-first from the root (the topological order); a link never reached sits on
    /// a cycle.
    fn joint_order(&self, root: usize) -> Result<Vec<usize>, ModelError> {
        let joints = &self.robot.joints;
        let mut order = Vec::new();
        let mut frontier = vec![root];
        let mut seen = vec![false; self.parent_of.len()];
        seen[root] = true;
        while let Some(l) = frontier.pop() {
            let children = (0..joints.len()).filter(|&j| self.parent_link(j) == l);
            for j in children.rev() {
                let c = self.child_link(j);
                if !seen[c] {
                    seen[c] = true;
                    order.push(j);
                    frontier.push(c);
                }
            }
        }
        if let Some(lost) = (0..self.parent_of.len()).find(|&i| !seen[i]) {
            let j = self.parent_of[lost].unwrap();
            return Err(ModelError::Unreachable {
                joint: joints[j].name.clone(),
                link: self.robot.links[lost].name.clone(),
                root: self.robot.links[root].name.clone(),
            });
        }
        Ok(order)
    }
}

/// What a single joint must satisfy on its own: finite numbers, a supported type.
fn check_joint(joint: &urdf_rs::Joint) -> Result<(), ModelError> {
    let non_finite = |what| Err(ModelError::NonFinite { joint: joint.name.clone(), what });
    if !finite(&joint.origin.xyz.0) || !finite(&joint.origin.rpy.0) {
        return non_finite("origin");
    }
    if !finite(&joint.axis.xyz.0) {
        return non_finite("axis");
    }
    use urdf_rs::JointType as T;
    match joint.joint_type {
        T::Fixed | T::Revolute | T::Continuous | T::Prismatic => Ok(()),
        ref other => Err(ModelError::UnsupportedType { joint: joint.name.clone(), kind: format!("{other:?}") }),
    }
}

/// One variable per moving joint that does not mimic another, in the URDF's declaration order
/// (as other tools number them), and the variable of each such joint.
fn actuated_variables(robot: &urdf_rs::Robot) -> Result<(Vec<Variable>, HashMap<usize, usize>), ModelError> {
    let mut variables = Vec::new();
    let mut var_of_joint = HashMap::new();
    for (j, joint) in robot.joints.iter().enumerate() {
        if joint.joint_type == urdf_rs::JointType::Fixed || joint.mimic.is_some() {
            continue;
        }
        let (lower, upper) = match joint.joint_type {
            urdf_rs::JointType::Continuous => (-CONTINUOUS_RANGE, CONTINUOUS_RANGE),
            _ => (joint.limit.lower, joint.limit.upper),
        };
        if !(lower.is_finite() && upper.is_finite() && lower <= upper) {
            return Err(ModelError::Limits { joint: joint.name.clone(), lower, upper });
        }
        var_of_joint.insert(j, variables.len());
        variables.push(Variable { name: joint.name.clone(), lower, upper });
    }
    Ok((variables, var_of_joint))
}

impl Kinematics {
    /// The kinematic tree of a parsed URDF: one root, no cycles, supported joint types, and
    /// mimic joints resolved onto the variable they follow.
    pub fn from_urdf(robot: &urdf_rs::Robot) -> Result<Kinematics, ModelError> {
        let topology = Topology::of(robot)?;
        let order = topology.joint_order(topology.root()?)?;
        let (variables, var_of_joint) = actuated_variables(robot)?;
        let joint_by_name: HashMap<&str, usize> = robot.joints.iter().enumerate().map(|(i, j)| (j.name.as_str(), i)).collect();
        let mut joints = Vec::with_capacity(order.len());
        for &j in &order {
            let joint = &robot.joints[j];
            let kind = match joint.joint_type {
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                _ => JointKind::Revolute,
            };
            let drive = if kind == JointKind::Fixed { None } else { Some(resolve_drive(robot, j, &joint_by_name, &var_of_joint)?) };
            let axis = Unit::try_new(Vector3::from(joint.axis.xyz.0), 1e-12).ok_or_else(|| ModelError::ZeroAxis(joint.name.clone()))?;
            joints.push(Joint {
                name: joint.name.clone(),
                kind,
                parent: topology.parent_link(j),
                child: topology.child_link(j),
                origin: pose(joint.origin.xyz.0, joint.origin.rpy.0),
                axis,
                drive,
            });
        }
        let mut links: Vec<Link> = robot.links.iter().map(|l| Link { name: l.name.clone(), parent_joint: None }).collect();
        for (k, joint) in joints.iter().enumerate() {
            links[joint.child].parent_joint = Some(k);
        }
        Ok(Kinematics { name: robot.name.clone(), links, joints, variables })
    }

    /// Index of the link called `name`.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Number of actuated variables.
    pub fn dof(&self) -> usize {
        self.variables.len()
    }

    /// Middle of every variable's range.
    pub fn mid_pose(&self) -> Vec<f64> {
        self.variables.iter().map(|v| 0.5 * (v.lower + v.upper)).collect()
    }

    /// Clamps `q` to the variables' limits.
    pub fn clamp(&self, q: &mut [f64]) {
        for (x, v) in q.iter_mut().zip(&self.variables) {
            *x = x.clamp(v.lower, v.upper);
        }
    }

    /// Indices of the joints from the root down to `link`, root first.
    pub fn chain(&self, link: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut l = link;
        while let Some(j) = self.links[l].parent_joint {
            out.push(j);
            l = self.joints[j].parent;
        }
        out.reverse();
        out
    }

    /// Variables that move `link`.
    pub fn variables_of(&self, link: usize) -> Vec<usize> {
        let mut v: Vec<usize> = self.chain(link).iter().filter_map(|&j| self.joints[j].drive.map(|d| d.var)).collect();
        v.sort();
        v.dedup();
        v
    }
}

/// Follow mimic references to the joint that owns a variable, composing multipliers and offsets.
fn resolve_drive(
    robot: &urdf_rs::Robot,
    j: usize,
    joint_by_name: &HashMap<&str, usize>,
    var_of_joint: &HashMap<usize, usize>,
) -> Result<Drive, ModelError> {
    let (mut multiplier, mut offset) = (1.0, 0.0);
    let mut current = j;
    for _ in 0..=robot.joints.len() {
        if let Some(&var) = var_of_joint.get(&current) {
            return Ok(Drive { var, multiplier, offset });
        }
        let joint = &robot.joints[current];
        let mimic = joint.mimic.as_ref().expect("non-variable moving joints mimic");
        let m = mimic.multiplier.unwrap_or(1.0);
        let o = mimic.offset.unwrap_or(0.0);
        if !(m.is_finite() && o.is_finite()) {
            return Err(ModelError::NonFinite { joint: joint.name.clone(), what: "mimic multiplier or offset" });
        }
        // So far angle = multiplier * leader + offset, and leader = m * next + o.
        offset += multiplier * o;
        multiplier *= m;
        current = *joint_by_name
            .get(mimic.joint.as_str())
            .ok_or_else(|| ModelError::MissingLeader { joint: joint.name.clone(), leader: mimic.joint.clone() })?;
        if robot.joints[current].joint_type == urdf_rs::JointType::Fixed {
            return Err(ModelError::FixedLeader { joint: joint.name.clone(), leader: mimic.joint.clone() });
        }
    }
    Err(ModelError::MimicCycle(robot.joints[j].name.clone()))
}
