//! Projective dynamics (Bouaziz et al. 2014) for cloth: the implicit-Euler step is the minimum of
//! inertia plus a sum of quadratic distances to per-element projections, solved by alternating a
//! local step (project each element) and a global step (one prefactored sparse solve).
//!
//! The energies follow DiffCloth (Li et al. 2022) so its parameters mean the same here:
//! - stretch: `k_stretch / 2 · A · |F − R|²` with F the 3×2 deformation gradient of a triangle
//!   and R its nearest matrix with orthonormal columns;
//! - bending: `k_bend / 2 · 3 / (A0 + A1) · |Σ wᵢ xᵢ − n̂ · |Σ wᵢ Xᵢ||²` over the four vertices of
//!   two triangles sharing an edge, with cotangent weights w (a discrete mean-curvature vector
//!   kept at its rest length);
//! - mass: `density` (kg/m²) times a third of each incident triangle's rest area.
//!
//! Every energy is isotropic in x, y and z, so the system matrix is n×n (not 3n×3n) and one
//! factorization solves the three coordinates at once. Attached (pinned) vertices are removed
//! from the unknowns: their rows and columns become identity and their coupling moves to the
//! right-hand side, so an attachment is exact rather than a stiff spring.

use super::mesh::ClothMesh;
use super::V3;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, LltRef, SymbolicCholesky, SymmetricOrdering};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Mat, Par, Side};
use serde::{Deserialize, Serialize};

/// Material of a fabric, with DiffCloth's names and units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fabric {
    /// Areal density (kg/m²).
    pub density: f64,
    /// Stretch stiffness `k_stiff_stretching` (N/m).
    pub stretch: f64,
    /// Bending stiffness `k_stiff_bending`.
    pub bend: f64,
    /// Coulomb friction coefficient against the ground.
    pub friction: f64,
}

impl Default for Fabric {
    fn default() -> Self {
        Fabric { density: 0.2, stretch: 1000.0, bend: 1.0, friction: 0.5 }
    }
}

/// One triangle's stretch element: F's column j is `Σₖ coeff[j][k] · x[v[k]]`.
#[derive(Clone, Copy, Debug)]
struct StretchElement {
    v: [u32; 3],
    coeff: [[f64; 3]; 2],
    weight: f64,
}

impl StretchElement {
    /// The deformation gradient's two columns at `x` and their projection (the nearest
    /// orthonormal pair): what the energy measures and the local step aims at.
    fn projection(&self, x: &[V3]) -> ([V3; 2], [V3; 2]) {
        let xs = self.v.map(|i| x[i as usize]);
        let col = |j: usize| xs[0] * self.coeff[j][0] + xs[1] * self.coeff[j][1] + xs[2] * self.coeff[j][2];
        let (c0, c1) = (col(0), col(1));
        let (r0, r1) = nearest_rotation(c0, c1);
        ([c0, c1], [r0, r1])
    }
}

#[derive(Clone, Copy, Debug)]
struct BendElement {
    v: [u32; 4],
    w: [f64; 4],
    rest_norm: f64,
    weight: f64,
}

impl BendElement {
    /// The discrete mean-curvature vector `Σ wᵢ xᵢ` at `x` and its projection (the same
    /// direction at the rest length; None where the vector vanishes and has no direction).
    fn projection(&self, x: &[V3]) -> (V3, Option<V3>) {
        let s: V3 = (0..4).map(|k| x[self.v[k] as usize] * self.w[k]).sum();
        let len = s.norm();
        (s, (len > 1e-12).then(|| s * (self.rest_norm / len)))
    }
}

/// The nearest 3×2 matrix with orthonormal columns to `[c0 c1]` (the polar factor), in closed
/// form: R = F (FᵀF)^(-1/2), with the 2×2 square root `(S + √det S · I) / √(tr S + 2√det S)`.
/// A collapsed triangle falls back to Gram-Schmidt on its columns.
pub(crate) fn nearest_rotation(c0: V3, c1: V3) -> (V3, V3) {
    let (a, b, d) = (c0.dot(&c0), c0.dot(&c1), c1.dot(&c1));
    let det = a * d - b * b;
    if det > 1e-24 * (a + d) * (a + d) && det > 0.0 {
        let s = det.sqrt();
        let t = (a + d + 2.0 * s).sqrt();
        // sqrt(S) = [[a + s, b], [b, d + s]] / t; its inverse:
        let (m00, m01, m11) = ((a + s) / t, b / t, (d + s) / t);
        let inv_det = 1.0 / (m00 * m11 - m01 * m01);
        let (i00, i01, i11) = (m11 * inv_det, -m01 * inv_det, m00 * inv_det);
        (c0 * i00 + c1 * i01, c0 * i01 + c1 * i11)
    } else {
        let e0 = if a > 1e-30 { c0 / a.sqrt() } else { V3::x() };
        let mut e1 = c1 - e0 * e0.dot(&c1);
        if e1.norm_squared() < 1e-30 {
            e1 = e0.cross(&(if e0.x.abs() < 0.9 { V3::x() } else { V3::y() }));
        }
        (e0, e1.normalize())
    }
}

fn cotangent(p: V3, q: V3, r: V3) -> f64 {
    let (u, v) = (q - p, r - p);
    u.dot(&v) / u.cross(&v).norm().max(1e-20)
}

/// The matrix of one step length and one fabric over one mesh, its factorization for the current
/// set of attached vertices, and the local step.
pub(crate) struct PdSystem {
    n: usize,
    stretch: Vec<StretchElement>,
    bend: Vec<BendElement>,
    /// Lumped mass / dt² per vertex.
    inertia: Vec<f64>,
    /// Upper triangle (with diagonal) in compressed columns, rows sorted.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    pinned: Vec<bool>,
    symbolic: SymbolicCholesky<usize>,
    factor: Vec<f64>,
    scratch: MemBuffer,
}

impl PdSystem {
    pub fn new(mesh: &ClothMesh, fabric: &Fabric, dt: f64) -> PdSystem {
        let n = mesh.vertex_count();
        let inertia: Vec<f64> = mesh.vertex_areas().iter().map(|a| fabric.density * a / (dt * dt)).collect();
        let stretch: Vec<StretchElement> = mesh
            .triangles
            .iter()
            .enumerate()
            .map(|(t, &v)| {
                let [a, b, c] = v.map(|i| mesh.rest[i as usize]);
                let (e1, e2) = (b - a, c - a);
                // Rest triangle in its own 2D frame: Dm = [[|e1|, e2·u], [0, e2·w]].
                let u = e1.normalize();
                let w = (e2 - u * u.dot(&e2)).normalize();
                let (d00, d01, d11) = (e1.norm(), e2.dot(&u), e2.dot(&w));
                // Dm⁻¹ = [[1/d00, -d01/(d00 d11)], [0, 1/d11]]; F = [e1 e2] Dm⁻¹.
                let (g00, g01, g11) = (1.0 / d00, -d01 / (d00 * d11), 1.0 / d11);
                // column 0 = e1 g00; column 1 = e1 g01 + e2 g11.
                let coeff = [[-g00, g00, 0.0], [-(g01 + g11), g01, g11]];
                StretchElement { v, coeff, weight: fabric.stretch * mesh.rest_area(t) }
            })
            .collect();
        let bend = if fabric.bend > 0.0 {
            mesh.bending_stencils()
                .into_iter()
                .map(|v| {
                    let [x0, x1, x2, x3] = v.map(|i| mesh.rest[i as usize]);
                    let (a0, a1) = (cotangent(x0, x1, x2), cotangent(x1, x0, x2));
                    let (b0, b1) = (cotangent(x0, x1, x3), cotangent(x1, x0, x3));
                    let w = [a1 + b1, a0 + b0, -(a0 + a1), -(b0 + b1)];
                    let rest_norm = (x0 * w[0] + x1 * w[1] + x2 * w[2] + x3 * w[3]).norm();
                    let area = 0.5 * ((x1 - x0).cross(&(x2 - x0)).norm() + (x1 - x0).cross(&(x3 - x0)).norm());
                    BendElement { v, w, rest_norm, weight: fabric.bend * 3.0 / area.max(1e-20) }
                })
                .collect()
        } else {
            Vec::new()
        };
        let (col_ptr, row_idx, values) = assemble(n, &inertia, &stretch, &bend);
        let symbolic_matrix = SymbolicSparseColMat::new_checked(n, n, col_ptr.clone(), None, row_idx.clone());
        let symbolic = factorize_symbolic_cholesky(symbolic_matrix.as_ref(), Side::Upper, SymmetricOrdering::Amd, Default::default())
            .expect("symbolic Cholesky of the cloth matrix");
        let scratch = MemBuffer::new(
            symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .or(symbolic.solve_in_place_scratch::<f64>(3, Par::Seq)),
        );
        let factor = vec![0.0; symbolic.len_val()];
        let mut system =
            PdSystem { n, stretch, bend, inertia, col_ptr, row_idx, values, pinned: vec![false; n], symbolic, factor, scratch };
        system.refactor();
        system
    }

    pub fn pinned(&self) -> &[bool] {
        &self.pinned
    }

    /// Changes which vertices are attached; refactors only when the set changes.
    pub(crate) fn set_pinned(&mut self, pinned: &[bool]) {
        assert_eq!(pinned.len(), self.n);
        if pinned != self.pinned.as_slice() {
            self.pinned = pinned.to_vec();
            self.refactor();
        }
    }

    fn refactor(&mut self) {
        let mut values = self.values.clone();
        for j in 0..self.n {
            for k in self.col_ptr[j]..self.col_ptr[j + 1] {
                let i = self.row_idx[k];
                if self.pinned[i] || self.pinned[j] {
                    values[k] = if i == j { 1.0 } else { 0.0 };
                }
            }
        }
        // SAFETY-free: the structure was checked when the symbolic matrix was built.
        let symbolic_matrix = SymbolicSparseColMat::new_checked(self.n, self.n, self.col_ptr.clone(), None, self.row_idx.clone());
        let matrix = SparseColMatRef::new(symbolic_matrix.as_ref(), &values);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                matrix,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.scratch),
                Default::default(),
            )
            .expect("the cloth matrix is positive definite (mass on every vertex)");
    }

    /// Right-hand side terms that do not change within a step: inertia `M/dt² · y` and, for free
    /// vertices, minus the coupling to the attached vertices at their targets `x`.
    pub(crate) fn constant_rhs(&self, predicted: &[V3], x: &[V3]) -> Vec<V3> {
        let mut rhs: Vec<V3> = predicted.iter().zip(&self.inertia).map(|(y, m)| y * *m).collect();
        for j in 0..self.n {
            for k in self.col_ptr[j]..self.col_ptr[j + 1] {
                let i = self.row_idx[k];
                if i == j {
                    continue;
                }
                let a = self.values[k];
                if self.pinned[j] && !self.pinned[i] {
                    rhs[i] -= x[j] * a;
                }
                if self.pinned[i] && !self.pinned[j] {
                    rhs[j] -= x[i] * a;
                }
            }
        }
        rhs
    }

    /// The elastic energy at `x`: each element's weighted squared distance to its projection
    /// (the quantity the local-global iterations minimize, less inertia).
    pub(crate) fn elastic_energy(&self, x: &[V3]) -> f64 {
        let mut energy = 0.0;
        for e in &self.stretch {
            let ([c0, c1], [r0, r1]) = e.projection(x);
            energy += 0.5 * e.weight * ((c0 - r0).norm_squared() + (c1 - r1).norm_squared());
        }
        for e in &self.bend {
            let (s, target) = e.projection(x);
            energy += 0.5 * e.weight * (s - target.unwrap_or_else(V3::zeros)).norm_squared();
        }
        energy
    }

    /// One local-global iteration from `x` in place.
    pub(crate) fn iterate(&mut self, constant: &[V3], x: &mut [V3]) {
        let mut rhs = Mat::<f64>::zeros(self.n, 3);
        let mut add = |i: u32, p: V3| {
            let i = i as usize;
            rhs[(i, 0)] += p.x;
            rhs[(i, 1)] += p.y;
            rhs[(i, 2)] += p.z;
        };
        for e in &self.stretch {
            let (_, [r0, r1]) = e.projection(x);
            for k in 0..3 {
                add(e.v[k], (r0 * e.coeff[0][k] + r1 * e.coeff[1][k]) * e.weight);
            }
        }
        for e in &self.bend {
            if e.rest_norm <= 1e-12 {
                continue; // flat at rest: the projection is the zero vector
            }
            let (_, Some(target)) = e.projection(x) else { continue };
            for k in 0..4 {
                add(e.v[k], target * (e.w[k] * e.weight));
            }
        }
        for i in 0..self.n {
            if self.pinned[i] {
                rhs[(i, 0)] = x[i].x;
                rhs[(i, 1)] = x[i].y;
                rhs[(i, 2)] = x[i].z;
            } else {
                rhs[(i, 0)] += constant[i].x;
                rhs[(i, 1)] += constant[i].y;
                rhs[(i, 2)] += constant[i].z;
            }
        }
        LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            rhs.as_mut(),
            Par::Seq,
            MemStack::new(&mut self.scratch),
        );
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = V3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)]);
        }
    }
}

/// Sums `M/dt² + Σ w cᵀc` into the upper triangle, entries in a fixed order (sorted triplets),
/// so the matrix — and every solve — is the same bytes on every run.
fn assemble(n: usize, inertia: &[f64], stretch: &[StretchElement], bend: &[BendElement]) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let mut triplets: Vec<(usize, usize, f64)> = Vec::with_capacity(n + stretch.len() * 12 + bend.len() * 20);
    for (i, m) in inertia.iter().enumerate() {
        triplets.push((i, i, *m));
    }
    let mut push_outer = |v: &[u32], c: &[f64], w: f64| {
        for a in 0..v.len() {
            for b in 0..v.len() {
                let (i, j) = (v[a] as usize, v[b] as usize);
                if i <= j {
                    triplets.push((i, j, w * c[a] * c[b]));
                }
            }
        }
    };
    for e in stretch {
        push_outer(&e.v, &e.coeff[0], e.weight);
        push_outer(&e.v, &e.coeff[1], e.weight);
    }
    for e in bend {
        push_outer(&e.v, &e.w, e.weight);
    }
    // Column-major order; a stable sort keeps element order for equal (row, col).
    triplets.sort_by_key(|a| (a.1, a.0));
    let mut col_ptr = vec![0usize; n + 1];
    let mut row_idx = Vec::new();
    let mut values: Vec<f64> = Vec::new();
    let mut last = (usize::MAX, usize::MAX);
    for (i, j, v) in triplets {
        if (i, j) == last {
            *values.last_mut().unwrap() += v;
        } else {
            row_idx.push(i);
            values.push(v);
            col_ptr[j + 1] += 1;
            last = (i, j);
        }
    }
    for j in 0..n {
        col_ptr[j + 1] += col_ptr[j];
    }
    (col_ptr, row_idx, values)
}
