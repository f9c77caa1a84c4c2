//! Mass properties of a closed, outward-oriented mesh by the divergence theorem
//! (signed tetrahedra from the origin), exact for polyhedra.

use crate::mesh::{cross, dot, TriMesh, Vec3};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
/// Volume, centre of mass and inertia of a closed mesh (uniform density).
pub struct MassProperties {
    /// Enclosed volume (positive for outward-facing triangles).
    pub volume: f64,
    /// Centre of mass.
    pub center_of_mass: Vec3,
    /// Inertia tensor about the centre of mass, for unit density, row-major.
    pub inertia_unit_density: [[f64; 3]; 3],
}

impl MassProperties {
    /// Properties of the same body scaled uniformly by `s`: volume ~ s^3, inertia ~ s^5.
    pub fn scaled(&self, s: f64) -> MassProperties {
        let mut inertia = self.inertia_unit_density;
        inertia.iter_mut().flatten().for_each(|x| *x *= s.powi(5));
        MassProperties {
            volume: self.volume * s.powi(3),
            center_of_mass: self.center_of_mass.map(|c| c * s),
            inertia_unit_density: inertia,
        }
    }
}

/// Mass properties of a closed, outward-oriented mesh (divergence theorem over its triangles).
pub fn mass_properties(mesh: &TriMesh) -> MassProperties {
    let mut volume = 0.0;
    let mut first = [0.0; 3];
    // Second moments ∫ x_i x_j dV about the origin.
    let mut second = [[0.0; 3]; 3];
    for f in 0..mesh.faces.len() {
        let [a, b, c] = mesh.triangle(f);
        let det = dot(a, cross(b, c));
        volume += det / 6.0;
        for i in 0..3 {
            first[i] += det * (a[i] + b[i] + c[i]) / 24.0;
            for j in 0..3 {
                // ∫ over the tetrahedron (0,a,b,c) of x_i x_j = det/120 * Σ (2 on equal, 1 on cross).
                let s = 2.0 * (a[i] * a[j] + b[i] * b[j] + c[i] * c[j])
                    + a[i] * b[j]
                    + a[j] * b[i]
                    + a[i] * c[j]
                    + a[j] * c[i]
                    + b[i] * c[j]
                    + b[j] * c[i];
                second[i][j] += det * s / 120.0;
            }
        }
    }
    let com = if volume.abs() > 0.0 { first.map(|x| x / volume) } else { [0.0; 3] };
    // Shift the second moments to the centre of mass, then I = tr(S) Id - S.
    let mut s = second;
    for i in 0..3 {
        for j in 0..3 {
            s[i][j] -= volume * com[i] * com[j];
        }
    }
    let trace = s[0][0] + s[1][1] + s[2][2];
    let mut inertia = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            inertia[i][j] = if i == j { trace - s[i][j] } else { -s[i][j] };
        }
    }
    MassProperties { volume, center_of_mass: com, inertia_unit_density: inertia }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedural;

    #[test]
    fn box_matches_closed_form() {
        let (a, b, c) = (1.0, 0.6, 0.4);
        let m = procedural::box_mesh([a, b, c]).transformed(|p| [p[0] + 2.0, p[1], p[2] - 1.0]);
        let mp = mass_properties(&m);
        let v = a * b * c;
        assert!((mp.volume - v).abs() < 1e-12);
        assert!((mp.center_of_mass[0] - 2.0).abs() < 1e-12 && (mp.center_of_mass[2] + 1.0).abs() < 1e-12);
        let ixx = v * (b * b + c * c) / 12.0;
        assert!((mp.inertia_unit_density[0][0] - ixx).abs() < 1e-12);
        assert!(mp.inertia_unit_density[0][1].abs() < 1e-12);
    }
}
