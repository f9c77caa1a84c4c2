//! Procedural objects for the built-in demo: primitives, superquadrics and a few booleans,
//! described by signed distance functions (negative inside) and meshed like rebuilt inputs.

use crate::mesh::{norm, TriMesh, Vec3};
use crate::remesh::{mesh_sdf, RemeshParams};
use rand::Rng;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
/// A procedural solid, in the unit frame (inside [-0.5, 0.5]^3).
pub enum Shape {
    /// A box with rounded edges.
    Box {
        /// Half extents.
        half: Vec3,
        /// Edge rounding radius.
        rounding: f64,
    },
    /// A sphere about the origin.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Half its height.
        half_height: f64,
    },
    /// A capsule along z.
    Capsule {
        /// Radius.
        radius: f64,
        /// Half the distance between the cap centres.
        half_length: f64,
    },
    /// A torus about z.
    Torus {
        /// Distance from the centre to the tube's centre line.
        major: f64,
        /// Tube radius.
        minor: f64,
    },
    /// Inside-outside function with semi-axes `radii` and shape exponents `e1` (z), `e2` (xy).
    Superquadric {
        /// Semi-axes.
        radii: Vec3,
        /// Exponent along z.
        e1: f64,
        /// Exponent in the xy plane.
        e2: f64,
    },
    /// Another shape moved by `offset`.
    Translated {
        /// The displacement.
        offset: Vec3,
        /// The shape moved.
        shape: Box<Shape>,
    },
    /// The union of shapes.
    Union {
        /// The shapes.
        shapes: Vec<Shape>,
    },
    /// `base` with `cut` removed.
    Difference {
        /// The shape cut from.
        base: Box<Shape>,
        /// The shape removed.
        cut: Box<Shape>,
    },
}

impl Shape {
    pub(crate) fn sdf(&self, p: Vec3) -> f64 {
        match self {
            Shape::Box { half, rounding } => {
                let q = [0, 1, 2].map(|k| p[k].abs() - (half[k] - rounding));
                let outside = norm(q.map(|c| c.max(0.0)));
                outside + q[0].max(q[1]).max(q[2]).min(0.0) - rounding
            }
            Shape::Sphere { radius } => norm(p) - radius,
            Shape::Cylinder { radius, half_height } => {
                let d = [(p[0] * p[0] + p[1] * p[1]).sqrt() - radius, p[2].abs() - half_height];
                d[0].max(d[1]).min(0.0) + (d[0].max(0.0).powi(2) + d[1].max(0.0).powi(2)).sqrt()
            }
            Shape::Capsule { radius, half_length } => {
                let z = p[2].clamp(-half_length, *half_length);
                norm([p[0], p[1], p[2] - z]) - radius
            }
            Shape::Torus { major, minor } => {
                let q = (p[0] * p[0] + p[1] * p[1]).sqrt() - major;
                (q * q + p[2] * p[2]).sqrt() - minor
            }
            Shape::Superquadric { radii, e1, e2 } => {
                let [x, y, z] = [0, 1, 2].map(|k| (p[k] / radii[k]).abs());
                let xy = (x.powf(2.0 / e2) + y.powf(2.0 / e2)).powf(e2 / e1);
                let f = (xy + z.powf(2.0 / e1)).powf(e1 / 2.0);
                // Scale the level function to roughly metric units near the surface.
                (f - 1.0) * radii.iter().cloned().fold(f64::INFINITY, f64::min)
            }
            Shape::Translated { offset, shape } => shape.sdf([p[0] - offset[0], p[1] - offset[1], p[2] - offset[2]]),
            Shape::Union { shapes } => shapes.iter().map(|s| s.sdf(p)).fold(f64::INFINITY, f64::min),
            Shape::Difference { base, cut } => base.sdf(p).max(-cut.sdf(p)),
        }
    }
}

/// The demo's family of shapes, drawn deterministically: index `i` picks the kind (cycling) and
/// the generator draws its proportions.
pub fn family_member(i: usize, rng: &mut impl Rng) -> (String, Shape) {
    let mut u = |lo: f64, hi: f64| rng.random_range(lo..hi);
    let (kind, shape) = match i % 8 {
        0 => ("box", Shape::Box { half: [0.5, u(0.2, 0.45), u(0.1, 0.4)], rounding: u(0.0, 0.05) }),
        1 => ("sphere", Shape::Sphere { radius: 0.5 }),
        2 => ("cylinder", Shape::Cylinder { radius: u(0.15, 0.35), half_height: 0.5 }),
        3 => ("capsule", Shape::Capsule { radius: u(0.12, 0.3), half_length: 0.25 }),
        4 => ("torus", Shape::Torus { major: 0.32, minor: u(0.1, 0.17) }),
        5 => ("superquadric", Shape::Superquadric { radii: [0.5, u(0.25, 0.5), u(0.2, 0.45)], e1: u(0.3, 1.5), e2: u(0.3, 1.5) }),
        6 => {
            let r = u(0.12, 0.2);
            (
                "dumbbell",
                Shape::Union {
                    shapes: vec![
                        Shape::Translated { offset: [0.0, 0.0, 0.5 - r], shape: Box::new(Shape::Sphere { radius: r }) },
                        Shape::Translated { offset: [0.0, 0.0, r - 0.5], shape: Box::new(Shape::Sphere { radius: r }) },
                        Shape::Cylinder { radius: r * 0.4, half_height: 0.5 - r },
                    ],
                },
            )
        }
        _ => {
            let wall = u(0.06, 0.12);
            (
                "mug",
                Shape::Difference {
                    base: Box::new(Shape::Cylinder { radius: 0.3, half_height: 0.5 }),
                    cut: Box::new(Shape::Translated {
                        offset: [0.0, 0.0, wall],
                        shape: Box::new(Shape::Cylinder { radius: 0.3 - wall, half_height: 0.5 }),
                    }),
                },
            )
        }
    };
    (format!("{kind}-{i:03}"), shape)
}

/// The watertight mesh of `shape`, through the remesh stage's field and marching tetrahedra.
pub fn mesh(shape: &Shape, params: &RemeshParams) -> Result<TriMesh, crate::remesh::RemeshError> {
    mesh_sdf([-0.55; 3], [0.55; 3], |p| shape.sdf(p), params)
}

/// An exact axis-aligned box with outward winding, centred at the origin.
pub fn box_mesh(size: Vec3) -> TriMesh {
    let h = size.map(|s| s / 2.0);
    let vertices = (0..8)
        .map(|c| [if c & 1 == 0 { -h[0] } else { h[0] }, if c & 2 == 0 { -h[1] } else { h[1] }, if c & 4 == 0 { -h[2] } else { h[2] }])
        .collect();
    let faces = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6], // z- and z+
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7], // y- and y+
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5], // x- and x+
    ];
    TriMesh::new(vertices, faces)
}
