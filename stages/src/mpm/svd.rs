//! Closed-form-cost 3x3 singular value decomposition for deformation gradients.
//!
//! MPM needs the polar rotation of every particle's deformation gradient every step, and the
//! singular values for plasticity. A general iterative SVD (nalgebra's) spends most of its time on
//! bookkeeping a 3x3 matrix does not need, so this follows the shape of McAdams et al., "Computing
//! the SVD of 3x3 matrices with minimal branching" (2011): a fixed number of Jacobi sweeps on the
//! symmetric F^T F give V, then Givens QR of F V gives U and the singular values. The result is
//! the "rotation variant": U and V are proper rotations and a reflection shows as a negative third
//! singular value, which is what elasticity models want (det F < 0 stays visible).

use super::{Mat3, Real, Vec3};

/// F = U diag(sigma) V^T with U, V rotations and sigma[0] >= sigma[1] >= |sigma[2]|.
#[derive(Clone, Copy, Debug)]
pub struct Svd {
    pub u: Mat3,
    pub sigma: Vec3,
    pub v: Mat3,
}

/// Jacobi sweeps over the three off-diagonal pairs. Near the identity (the common case in MPM)
/// two sweeps already converge to float precision; four cover strongly sheared particles.
const SWEEPS: usize = 4;

pub fn svd3(f: &Mat3) -> Svd {
    let mut s = f.transpose() * f;
    let mut v = Mat3::identity();
    for _ in 0..SWEEPS {
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            jacobi_rotate(&mut s, &mut v, p, q);
        }
    }
    // Order the eigenvalues of F^T F (squared singular values) from largest to smallest,
    // swapping columns of V and flipping one sign so V stays a rotation.
    let mut lambda = [s[(0, 0)], s[(1, 1)], s[(2, 2)]];
    for (a, b) in [(0, 1), (0, 2), (1, 2)] {
        if lambda[a] < lambda[b] {
            lambda.swap(a, b);
            v.swap_columns(a, b);
            let neg = -v.column(b);
            v.set_column(b, &neg);
        }
    }
    let (u, r) = givens_qr(&(f * v));
    Svd { u, sigma: Vec3::new(r[(0, 0)], r[(1, 1)], r[(2, 2)]), v }
}

/// One Jacobi rotation in the (p, q) plane zeroing s[p][q]; accumulates it into v.
fn jacobi_rotate(s: &mut Mat3, v: &mut Mat3, p: usize, q: usize) {
    let spq = s[(p, q)];
    if spq.abs() <= Real::MIN_POSITIVE {
        return;
    }
    let theta = (s[(q, q)] - s[(p, p)]) / (2.0 * spq);
    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
    let c = 1.0 / (t * t + 1.0).sqrt();
    let sn = t * c;
    let mut j = Mat3::identity();
    j[(p, p)] = c;
    j[(q, q)] = c;
    j[(p, q)] = sn;
    j[(q, p)] = -sn;
    *s = j.transpose() * *s * j;
    s[(p, q)] = 0.0;
    s[(q, p)] = 0.0;
    *v *= j;
}

/// B = Q R by three Givens rotations; Q is a rotation and R upper triangular with
/// R[0][0], R[1][1] >= 0 (the sign of det B lands on R[2][2]).
fn givens_qr(b: &Mat3) -> (Mat3, Mat3) {
    let mut r = *b;
    let mut q = Mat3::identity();
    for (row_a, row_b, col) in [(0, 1, 0), (0, 2, 0), (1, 2, 1)] {
        let (x, y) = (r[(row_a, col)], r[(row_b, col)]);
        let h = (x * x + y * y).sqrt();
        let (c, s) = if h > Real::MIN_POSITIVE { (x / h, y / h) } else { (1.0, 0.0) };
        // G rotates rows a and b so that r[b][col] becomes zero.
        for k in 0..3 {
            let (ra, rb) = (r[(row_a, k)], r[(row_b, k)]);
            r[(row_a, k)] = c * ra + s * rb;
            r[(row_b, k)] = -s * ra + c * rb;
        }
        // Q accumulates G^T on the right.
        for k in 0..3 {
            let (qa, qb) = (q[(k, row_a)], q[(k, row_b)]);
            q[(k, row_a)] = c * qa + s * qb;
            q[(k, row_b)] = -s * qa + c * qb;
        }
    }
    (q, r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn check(f: Mat3) {
        let d = svd3(&f);
        let back = d.u * Mat3::from_diagonal(&d.sigma) * d.v.transpose();
        let scale = f.norm().max(1.0);
        assert!((back - f).norm() / scale < 2e-5, "reconstruction {f} -> {back}");
        for m in [d.u, d.v] {
            assert!((m.transpose() * m - Mat3::identity()).norm() < 1e-5);
            assert!((m.determinant() - 1.0).abs() < 1e-5);
        }
        assert!(d.sigma[0] >= d.sigma[1] - 1e-6 && d.sigma[1] >= d.sigma[2].abs() - 1e-6, "{:?}", d.sigma);
    }

    #[test]
    fn reconstructs_random_and_degenerate_matrices() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        check(Mat3::identity());
        check(Mat3::zeros());
        check(Mat3::from_diagonal(&Vec3::new(1.0, 1.0, -1.0)));
        check(Mat3::from_diagonal(&Vec3::new(0.5, 2.0, 1.0)));
        for _ in 0..2000 {
            let near_identity: bool = rng.random();
            let mut f = Mat3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            if near_identity {
                f = Mat3::identity() + f * 0.05;
            }
            check(f);
        }
    }
}
