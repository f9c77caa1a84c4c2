//! Articulated objects given as URDF: a base and one moving link (or a group of links welded
//! to it) on a single revolute, continuous or prismatic joint. Loads the meshes of both sides
//! at joint value 0 (clamped into the limits), in the URDF root frame.

use crate::input::hands::resolve_mesh;
use crate::input::python;
use anyhow::Context;
use contactforge_stages::articulated::{Joint, JointKind};
use contactforge_stages::hand::geometry;
use contactforge_stages::hand::model::{self, Kinematics};
use contactforge_stages::TriMesh;
use nalgebra::Point3;
use sha2::{Digest, Sha256};
use std::path::Path;

pub struct Parts {
    pub base: TriMesh,
    pub part: TriMesh,
    pub joint: Joint,
}

fn read(path: &Path) -> anyhow::Result<(String, urdf_rs::Robot)> {
    let text = std::fs::read_to_string(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => anyhow::anyhow!("file not found"),
        _ => anyhow::anyhow!("cannot read file: {e}"),
    })?;
    let robot = urdf_rs::read_from_string(&text).map_err(|e| anyhow::anyhow!("not a valid URDF: {e}"))?;
    Ok((text, robot))
}

/// sha256 over the URDF and every mesh file it names.
pub fn content_hash(path: &Path) -> anyhow::Result<String> {
    let (text, robot) = read(path)?;
    let mut h = Sha256::new();
    h.update(Sha256::digest(text.as_bytes()));
    for link in &robot.links {
        let geoms = link.collision.iter().map(|c| &c.geometry).chain(link.visual.iter().map(|v| &v.geometry));
        for g in geoms {
            if let urdf_rs::Geometry::Mesh { filename, .. } = g {
                let file = resolve_mesh(filename, path)?;
                h.update(Sha256::digest(std::fs::read(&file).with_context(|| format!("cannot read mesh {}", file.display()))?));
            }
        }
    }
    Ok(hex::encode(h.finalize()))
}

pub fn load(path: &Path) -> anyhow::Result<Parts> {
    let (_, mut robot) = read(path)?;
    // Collision geometry describes the solid; links without any fall back to their visuals.
    for link in &mut robot.links {
        if link.collision.is_empty() {
            link.collision = link
                .visual
                .iter()
                .map(|v| urdf_rs::Collision { name: v.name.clone(), origin: v.origin.clone(), geometry: v.geometry.clone() })
                .collect();
        }
        link.visual.clear();
    }
    let kin = Kinematics::from_urdf(&robot).map_err(|e| anyhow::anyhow!("{e}"))?;
    anyhow::ensure!(
        kin.dof() == 1,
        "an articulated object needs exactly one moving joint, found {} ({})",
        kin.dof(),
        kin.variables.iter().map(|v| v.name.as_str()).collect::<Vec<_>>().join(", ")
    );
    let var = &kin.variables[0];
    let q0 = 0.0f64.clamp(var.lower, var.upper);
    let poses = kin.link_poses(&[q0]);
    let load_mesh = |filename: &str| -> anyhow::Result<TriMesh> {
        let file = resolve_mesh(filename, path)?;
        python::load_mesh(&file).with_context(|| format!("mesh {}", file.display()))
    };
    let geometry = geometry::from_urdf(&robot, &mut |f: &str| load_mesh(f).map_err(|e| format!("{e:#}")))?;
    let (mut base, mut part) = (TriMesh::default(), TriMesh::default());
    for m in &geometry.collision {
        let link = kin.link(&m.link).expect("geometry names URDF links");
        let target = if kin.variables_of(link).is_empty() { &mut base } else { &mut part };
        let offset = target.vertices.len() as u32;
        target.vertices.extend(m.mesh.vertices.iter().map(|v| {
            let p = poses[link] * Point3::from(*v);
            [p.x, p.y, p.z]
        }));
        target.faces.extend(m.mesh.faces.iter().map(|f| f.map(|i| i + offset)));
    }
    anyhow::ensure!(!base.faces.is_empty(), "no geometry on the fixed side of joint `{}`", var.name);
    anyhow::ensure!(!part.faces.is_empty(), "no geometry on the moving side of joint `{}`", var.name);
    let j = kin.joints.iter().find(|j| j.drive.is_some()).expect("one moving joint");
    let frame = poses[j.child];
    let axis = frame.rotation * j.axis.into_inner();
    let kind = match j.kind {
        model::JointKind::Prismatic => JointKind::Prismatic,
        _ => JointKind::Revolute,
    };
    let t = frame.translation.vector;
    Ok(Parts {
        base,
        part,
        joint: Joint { kind, axis: [axis.x, axis.y, axis.z], origin: [t.x, t.y, t.z], range: [var.lower - q0, var.upper - q0] },
    })
}
