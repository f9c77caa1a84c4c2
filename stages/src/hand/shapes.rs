//! Triangle meshes of URDF primitive geometry (box, sphere, cylinder and capsule along z,
//! centred at the origin), so primitive links are sampled like mesh links.

use crate::mesh::{TriMesh, Vec3};
use crate::procedural::box_mesh;
use std::f64::consts::PI;

pub(crate) fn cuboid(size: Vec3) -> TriMesh {
    box_mesh(size)
}

/// A surface of revolution around z: `rings` gives (z, radius) from bottom to top; a ring of
/// radius 0 becomes a pole.
fn revolve(rings: &[(f64, f64)], segments: usize) -> TriMesh {
    let mut vertices = Vec::new();
    let mut starts = Vec::new();
    for &(z, r) in rings {
        starts.push(vertices.len() as u32);
        if r == 0.0 {
            vertices.push([0.0, 0.0, z]);
        } else {
            for s in 0..segments {
                let a = 2.0 * PI * s as f64 / segments as f64;
                vertices.push([r * a.cos(), r * a.sin(), z]);
            }
        }
    }
    let ring = |i: usize, s: usize| -> u32 {
        if rings[i].1 == 0.0 {
            starts[i]
        } else {
            starts[i] + (s % segments) as u32
        }
    };
    let mut faces = Vec::new();
    for i in 0..rings.len() - 1 {
        for s in 0..segments {
            let (a, b, c, d) = (ring(i, s), ring(i, s + 1), ring(i + 1, s), ring(i + 1, s + 1));
            if a != b {
                faces.push([a, b, d]);
            }
            if c != d {
                faces.push([a, d, c]);
            }
        }
    }
    TriMesh::new(vertices, faces)
}

/// A UV sphere of `radius` about the origin.
pub fn sphere(radius: f64) -> TriMesh {
    let n = 12;
    let rings: Vec<(f64, f64)> = (0..=n)
        .map(|i| {
            let t = PI * i as f64 / n as f64;
            let r = radius * t.sin();
            (-radius * t.cos(), if i == 0 || i == n { 0.0 } else { r })
        })
        .collect();
    revolve(&rings, 24)
}

/// A closed cylinder of `radius` and `length` along z, centred at the origin.
pub fn cylinder(radius: f64, length: f64) -> TriMesh {
    let h = length / 2.0;
    revolve(&[(-h, 0.0), (-h, radius), (h, radius), (h, 0.0)], 24)
}

pub(crate) fn capsule(radius: f64, length: f64) -> TriMesh {
    let h = length / 2.0;
    let n = 6;
    let mut rings = vec![(-h - radius, 0.0)];
    for i in 1..=n {
        let t = PI / 2.0 * i as f64 / n as f64;
        rings.push((-h - radius * t.cos(), radius * t.sin()));
    }
    for i in 0..n {
        let t = PI / 2.0 * i as f64 / n as f64;
        rings.push((h + radius * t.sin(), radius * t.cos()));
    }
    rings.push((h + radius, 0.0));
    revolve(&rings, 24)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mass::mass_properties;

    #[test]
    fn primitives_are_closed_and_outward() {
        let r = 0.5;
        let v = mass_properties(&sphere(r)).volume;
        assert!((v - 4.0 / 3.0 * PI * r.powi(3)).abs() / v < 0.03, "sphere volume {v}");
        let v = mass_properties(&cylinder(r, 2.0)).volume;
        assert!((v - PI * r * r * 2.0).abs() / v < 0.03, "cylinder volume {v}");
        let v = mass_properties(&capsule(r, 1.0)).volume;
        let want = PI * r * r + 4.0 / 3.0 * PI * r.powi(3);
        assert!((v - want).abs() / v < 0.03, "capsule volume {v} vs {want}");
    }
}
