//! Every link's visual and collision geometry as meshes in the link frame. Primitives are
//! meshed here; mesh files come from the caller's loader, which owns file access.

use super::collision::Solid;
use super::model::pose;
use super::{shapes, HandGeometry, LinkMesh, LinkSolid};
use crate::mesh::TriMesh;
use nalgebra::Point3;

/// Loads a mesh file the URDF names (the caller owns file access); the error is one line.
pub(crate) type MeshLoader<'a> = dyn FnMut(&str) -> Result<TriMesh, String> + 'a;

/// Why a link's geometry cannot be built.
// The `#[error]` text of each case documents it and names its fields.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum GeometryError {
    #[error("{kind} geometry of link `{link}`: {why}")]
    Element { kind: &'static str, link: String, why: String },
    #[error("{kind} origin of link `{link}` is not finite")]
    Origin { kind: &'static str, link: String },
}

/// Every link's visual and collision meshes and its exact collision solids.
pub fn from_urdf(robot: &urdf_rs::Robot, load: &mut MeshLoader) -> Result<HandGeometry, GeometryError> {
    let mut out = HandGeometry::default();
    for link in &robot.links {
        let mut place = |kind: &'static str, origin: &urdf_rs::Pose, geometry: &urdf_rs::Geometry| -> Result<LinkMesh, GeometryError> {
            let mesh = geometry_mesh(geometry, load).map_err(|why| GeometryError::Element { kind, link: link.name.clone(), why })?;
            if !origin.xyz.iter().chain(origin.rpy.iter()).all(|x| x.is_finite()) {
                return Err(GeometryError::Origin { kind, link: link.name.clone() });
            }
            let iso = pose(origin.xyz.0, origin.rpy.0);
            Ok(LinkMesh {
                link: link.name.clone(),
                mesh: mesh.transformed(|v| {
                    let p = iso * Point3::from(v);
                    [p.x, p.y, p.z]
                }),
            })
        };
        for v in &link.visual {
            out.visual.push(place("visual", &v.origin, &v.geometry)?);
        }
        for c in &link.collision {
            let placed = place("collision", &c.origin, &c.geometry)?;
            // The exact solid, in the element frame: primitives as they are, meshes (their
            // scale applied) as vertices for a convex hull.
            let iso = pose(c.origin.xyz.0, c.origin.rpy.0);
            let inverse = iso.inverse();
            let solid = match &c.geometry {
                urdf_rs::Geometry::Box { size } => Solid::Box(size.0),
                urdf_rs::Geometry::Sphere { radius } => Solid::Sphere(*radius),
                urdf_rs::Geometry::Cylinder { radius, length } => Solid::Cylinder { radius: *radius, length: *length },
                urdf_rs::Geometry::Capsule { radius, length } => Solid::Capsule { radius: *radius, length: *length },
                urdf_rs::Geometry::Mesh { .. } => Solid::Mesh {
                    vertices: placed
                        .mesh
                        .vertices
                        .iter()
                        .map(|v| {
                            let p = inverse * Point3::from(*v);
                            [p.x, p.y, p.z]
                        })
                        .collect(),
                    faces: placed.mesh.faces.clone(),
                },
            };
            out.solids.push(LinkSolid { link: link.name.clone(), origin: iso, solid });
            out.collision.push(placed);
        }
    }
    Ok(out)
}

fn geometry_mesh(geometry: &urdf_rs::Geometry, load: &mut MeshLoader) -> Result<TriMesh, String> {
    use urdf_rs::Geometry as G;
    let positive = |what: &str, x: f64| -> Result<f64, String> {
        if !(x.is_finite() && x > 0.0) {
            return Err(format!("{what} must be positive and finite (got {x})"));
        }
        Ok(x)
    };
    Ok(match geometry {
        G::Box { size } => shapes::cuboid([positive("box size", size[0])?, positive("box size", size[1])?, positive("box size", size[2])?]),
        G::Sphere { radius } => shapes::sphere(positive("sphere radius", *radius)?),
        G::Cylinder { radius, length } => shapes::cylinder(positive("cylinder radius", *radius)?, positive("cylinder length", *length)?),
        G::Capsule { radius, length } => shapes::capsule(positive("capsule radius", *radius)?, positive("capsule length", *length)?),
        G::Mesh { filename, scale } => {
            let mesh = load(filename)?;
            let s = scale.map(|s| s.0).unwrap_or([1.0; 3]);
            if !s.iter().all(|x| x.is_finite() && *x != 0.0) {
                return Err(format!("mesh `{filename}` has a zero or non-finite scale"));
            }
            mesh.transformed(|v| [v[0] * s[0], v[1] * s[1], v[2] * s[2]])
        }
    })
}
