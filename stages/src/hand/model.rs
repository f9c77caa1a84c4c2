//! The kinematic tree of a hand, built from a parsed URDF: links, joints in parent-before-child
//! order, and the actuated variables (mimic joints resolved onto the joint they follow).

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::HashMap;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    Fixed,
    Revolute,
    Prismatic,
}

/// How a joint follows an actuated variable: `angle = multiplier * q[var] + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drive {
    pub var: usize,
    pub multiplier: f64,
    pub offset: f64,
}

#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent: usize,
    pub child: usize,
    /// Child joint frame in the parent link frame at zero displacement.
    pub origin: Isometry3<f64>,
    /// Motion axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    pub drive: Option<Drive>,
}

#[derive(Clone, Debug)]
pub struct Variable {
    /// Name of the URDF joint that owns the variable.
    pub name: String,
    pub lower: f64,
    pub upper: f64,
}

#[derive(Clone, Debug)]
pub struct Link {
    pub name: String,
    /// Index of the joint whose child this link is; `None` for the root.
    pub parent_joint: Option<usize>,
}

#[derive(Clone, Debug)]
pub struct Kinematics {
    pub name: String,
    pub links: Vec<Link>,
    /// Topological order: a joint's parent link is placed by an earlier joint (or is the root).
    pub joints: Vec<Joint>,
    pub variables: Vec<Variable>,
}

/// A URDF that cannot become a kinematic tree; the message names the link or joint.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ModelError(pub String);

fn err<T>(msg: String) -> Result<T, ModelError> {
    Err(ModelError(msg))
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

pub fn pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
}

/// Limits used for continuous joints, which have none: one full turn.
const CONTINUOUS_RANGE: f64 = std::f64::consts::PI;

impl Kinematics {
    pub fn from_urdf(robot: &urdf_rs::Robot) -> Result<Kinematics, ModelError> {
        let mut link_index = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if link_index.insert(l.name.clone(), i).is_some() {
                return err(format!("link `{}` is defined twice", l.name));
            }
        }
        if robot.links.is_empty() {
            return err("the URDF has no links".into());
        }
        let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
        for (j, joint) in robot.joints.iter().enumerate() {
            let find = |name: &str, role: &str| {
                link_index
                    .get(name)
                    .copied()
                    .ok_or_else(|| ModelError(format!("joint `{}` names {role} link `{name}`, which does not exist", joint.name)))
            };
            let parent = find(&joint.parent.link, "parent")?;
            let child = find(&joint.child.link, "child")?;
            if parent == child {
                return err(format!("joint `{}` connects link `{}` to itself", joint.name, joint.child.link));
            }
            if let Some(other) = parent_of[child] {
                return err(format!(
                    "link `{}` has two parent joints (`{}` and `{}`); a hand must be a tree",
                    joint.child.link, robot.joints[other].name, joint.name
                ));
            }
            parent_of[child] = Some(j);
            if !finite(&joint.origin.xyz.0) || !finite(&joint.origin.rpy.0) {
                return err(format!("joint `{}` has a non-finite origin", joint.name));
            }
            if !finite(&joint.axis.xyz.0) {
                return err(format!("joint `{}` has a non-finite axis", joint.name));
            }
            use urdf_rs::JointType as T;
            match joint.joint_type {
                T::Fixed | T::Revolute | T::Continuous | T::Prismatic => {}
                ref other => {
                    return err(format!(
                        "joint `{}` has type {other:?}, which a hand model does not support (use fixed, revolute, continuous or prismatic)",
                        joint.name
                    ))
                }
            }
        }
        let roots: Vec<usize> = (0..robot.links.len()).filter(|&i| parent_of[i].is_none()).collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => {
                // Walk up from any link until a link repeats: those joints close the cycle.
                let mut seen = vec![false; robot.links.len()];
                let mut l = 0;
                while !seen[l] {
                    seen[l] = true;
                    l = link_index[&robot.joints[parent_of[l].unwrap()].parent.link];
                }
                let mut names = Vec::new();
                let start = l;
                loop {
                    let j = parent_of[l].unwrap();
                    names.push(robot.joints[j].name.as_str());
                    l = link_index[&robot.joints[j].parent.link];
                    if l == start {
                        break;
                    }
                }
                return err(format!("the joints form a cycle ({}): a hand must be a tree", names.join(" <- ")));
            }
            many => {
                let names: Vec<&str> = many.iter().map(|&i| robot.links[i].name.as_str()).collect();
                return err(format!("the links do not form one tree: {} roots ({})", names.len(), names.join(", ")));
            }
        };

        // Breadth-first from the root gives the topological joint order; links never reached
        // sit on a cycle.
        let mut order = Vec::new();
        let mut frontier = vec![root];
        let mut seen = vec![false; robot.links.len()];
        seen[root] = true;
        while let Some(l) = frontier.pop() {
            let mut children: Vec<usize> = (0..robot.joints.len()).filter(|&j| link_index[&robot.joints[j].parent.link] == l).collect();
            children.sort();
            for j in children.into_iter().rev() {
                let c = link_index[&robot.joints[j].child.link];
                if !seen[c] {
                    seen[c] = true;
                    order.push(j);
                    frontier.push(c);
                }
            }
        }
        if let Some(lost) = (0..robot.links.len()).find(|&i| !seen[i]) {
            let j = parent_of[lost].unwrap();
            return err(format!(
                "joint `{}` closes a cycle: link `{}` cannot be reached from the root `{}`",
                robot.joints[j].name, robot.links[lost].name, robot.links[root].name
            ));
        }

        // Variables: one per moving joint that does not mimic another.
        let joint_by_name: HashMap<&str, usize> = robot.joints.iter().enumerate().map(|(i, j)| (j.name.as_str(), i)).collect();
        let mut variables = Vec::new();
        let mut var_of_joint: HashMap<usize, usize> = HashMap::new();
        // Declaration order, as the URDF lists them (and as other tools number them).
        for (j, joint) in robot.joints.iter().enumerate() {
            if joint.joint_type == urdf_rs::JointType::Fixed || joint.mimic.is_some() {
                continue;
            }
            let (lower, upper) = match joint.joint_type {
                urdf_rs::JointType::Continuous => (-CONTINUOUS_RANGE, CONTINUOUS_RANGE),
                _ => (joint.limit.lower, joint.limit.upper),
            };
            if !(lower.is_finite() && upper.is_finite() && lower <= upper) {
                return err(format!("joint `{}` needs finite limits with lower <= upper (got {lower} .. {upper})", joint.name));
            }
            var_of_joint.insert(j, variables.len());
            variables.push(Variable { name: joint.name.clone(), lower, upper });
        }

        let mut joints = Vec::with_capacity(order.len());
        let link_slot = |name: &str| link_index[name];
        for &j in &order {
            let joint = &robot.joints[j];
            let kind = match joint.joint_type {
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                _ => JointKind::Revolute,
            };
            let drive = if kind == JointKind::Fixed { None } else { Some(resolve_drive(robot, j, &joint_by_name, &var_of_joint)?) };
            let axis = Vector3::from(joint.axis.xyz.0);
            let axis = Unit::try_new(axis, 1e-12).ok_or_else(|| ModelError(format!("joint `{}` has a zero axis", joint.name)))?;
            joints.push(Joint {
                name: joint.name.clone(),
                kind,
                parent: link_slot(&joint.parent.link),
                child: link_slot(&joint.child.link),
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

    pub fn link(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    pub fn dof(&self) -> usize {
        self.variables.len()
    }

    /// Middle of every variable's range.
    pub fn mid_pose(&self) -> Vec<f64> {
        self.variables.iter().map(|v| 0.5 * (v.lower + v.upper)).collect()
    }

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
            return err(format!("joint `{}` has a non-finite mimic multiplier or offset", joint.name));
        }
        // So far angle = multiplier * leader + offset, and leader = m * next + o.
        offset += multiplier * o;
        multiplier *= m;
        current = *joint_by_name
            .get(mimic.joint.as_str())
            .ok_or_else(|| ModelError(format!("joint `{}` mimics `{}`, which does not exist", joint.name, mimic.joint)))?;
        if robot.joints[current].joint_type == urdf_rs::JointType::Fixed {
            return err(format!("joint `{}` mimics fixed joint `{}`", joint.name, mimic.joint));
        }
    }
    err(format!("joint `{}` is part of a mimic cycle", robot.joints[j].name))
}
