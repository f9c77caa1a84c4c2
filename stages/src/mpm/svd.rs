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
pub(crate) struct Svd {
    pub u: Mat3,
    pub(crate) sigma: Vec3,
    pub v: Mat3,
}

/// Jacobi sweeps over the three off-diagonal pairs. Near the identity (the common case in MPM)
/// two sweeps already converge to float precision; four cover strongly sheared particles.
const SWEEPS: usize = 4;

#[cfg(test)]
pub(crate) fn svd3(f: &Mat3) -> Svd {
    let mut v = Mat3::identity();
    decompose(f, &mut v, SWEEPS)
}

/// Like [`svd3`], starting the Jacobi iteration from the V of the previous step: a particle's F
/// changes little per step, so V^T F^T F V is usually already nearly diagonal and a single
/// sweep restores float precision. Sweeps stop once the off-diagonal part is at rounding level,
/// so cold or nearly degenerate cases still get up to the full count. `v` is updated in place;
/// pass `renormalize` now and then (every few steps) to undo its rounding drift.
#[inline(always)]
pub(crate) fn svd3_warm(f: &Mat3, v: &mut Mat3, renormalize: bool) -> Svd {
    if renormalize {
        *v = orthonormalized(v);
    }
    decompose(f, v, SWEEPS)
}

/// Off-diagonal mass, relative to the trace, below which a sweep changes nothing in f32/f64.
const CONVERGED: Real = 4.0 * Real::EPSILON;

#[inline(always)]
fn decompose(f: &Mat3, v_io: &mut Mat3, max_sweeps: usize) -> Svd {
    let mut v = *v_io;
    // B = F V and S = B^T B = V^T F^T F V; each Jacobi rotation J turns them into B J and
    // J^T S J, so B never has to be recomputed from F.
    let mut b = f * v;
    let mut s = b.transpose() * b;
    for _ in 0..max_sweeps {
        let off = s[(0, 1)].abs() + s[(0, 2)].abs() + s[(1, 2)].abs();
        if off <= CONVERGED * (s[(0, 0)] + s[(1, 1)] + s[(2, 2)]) {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            jacobi_rotate(&mut s, &mut v, &mut b, p, q);
        }
    }
    // Order the eigenvalues of F^T F (squared singular values) from largest to smallest,
    // swapping columns of V and B and flipping one sign so V stays a rotation.
    let mut lambda = [s[(0, 0)], s[(1, 1)], s[(2, 2)]];
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        if lambda[i] < lambda[j] {
            lambda.swap(i, j);
            for m in [&mut v, &mut b] {
                m.swap_columns(i, j);
                let neg = -m.column(j);
                m.set_column(j, &neg);
            }
        }
    }
    *v_io = v;
    let (u, sigma) = gram_schmidt_qr(&b);
    Svd { u, sigma, v }
}

/// Gram-Schmidt on the first two columns, the third as their cross product (a rotation).
fn orthonormalized(m: &Mat3) -> Mat3 {
    let a = m.column(0).normalize();
    let b = m.column(1) - a * a.dot(&m.column(1));
    let b = b.normalize();
    let c = a.cross(&b);
    Mat3::from_columns(&[a, b, c])
}

/// One Jacobi rotation in the (p, q) plane zeroing s[p][q]; accumulates it into v. Only the
/// two rows and columns the rotation mixes are touched.
#[inline(always)]
fn jacobi_rotate(s: &mut Mat3, v: &mut Mat3, b: &mut Mat3, p: usize, q: usize) {
    let spq = s[(p, q)];
    if spq.abs() <= Real::MIN_POSITIVE {
        return;
    }
    let theta = (s[(q, q)] - s[(p, p)]) / (2.0 * spq);
    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
    let c = 1.0 / (t * t + 1.0).sqrt();
    let sn = t * c;
    let r = 3 - p - q;
    let (srp, srq) = (s[(r, p)], s[(r, q)]);
    s[(p, p)] -= t * spq;
    s[(q, q)] += t * spq;
    s[(p, q)] = 0.0;
    s[(q, p)] = 0.0;
    s[(r, p)] = c * srp - sn * srq;
    s[(p, r)] = s[(r, p)];
    s[(r, q)] = sn * srp + c * srq;
    s[(q, r)] = s[(r, q)];
    for m in [v, b] {
        for k in 0..3 {
            let (mp, mq) = (m[(k, p)], m[(k, q)]);
            m[(k, p)] = c * mp - sn * mq;
            m[(k, q)] = sn * mp + c * mq;
        }
    }
}

/// B = Q R by Gram-Schmidt, keeping only R's diagonal: B = F V has (nearly) orthogonal columns
/// once V diagonalizes F^T F, so the dropped off-diagonal entries are at rounding level. Q is a
/// rotation; its third column is the cross product of the first two, so a reflection in F shows
/// as a negative third singular value. Degenerate columns (a crushed particle) get an arbitrary
/// orthogonal direction.
#[inline(always)]
fn gram_schmidt_qr(b: &Mat3) -> (Mat3, Vec3) {
    let tiny = Real::MIN_POSITIVE.sqrt();
    let b0 = b.column(0).into_owned();
    let r0 = b0.norm();
    let u0 = if r0 > tiny { b0 / r0 } else { Vec3::x() };
    let b1 = b.column(1) - u0 * u0.dot(&b.column(1));
    let r1 = b1.norm();
    let u1 = if r1 > tiny {
        b1 / r1
    } else {
        // Any unit vector orthogonal to u0.
        let helper = if u0.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
        u0.cross(&helper).normalize()
    };
    let u2 = u0.cross(&u1);
    let r2 = u2.dot(&b.column(2));
    (Mat3::from_columns(&[u0, u1, u2]), Vec3::new(r0, r1, r2))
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
    fn warm_start_tracks_a_slowly_changing_matrix() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..50 {
            let mut f = Mat3::identity();
            let mut v = Mat3::identity();
            let rate = Mat3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            for step in 0..400 {
                let jitter = Mat3::from_fn(|_, _| rng.random_range(-1.0..1.0));
                f = (Mat3::identity() + (rate + jitter) * 2e-3) * f;
                let d = svd3_warm(&f, &mut v, step % 16 == 0);
                let back = d.u * Mat3::from_diagonal(&d.sigma) * d.v.transpose();
                assert!((back - f).norm() / f.norm() < 1e-5, "step {step}: {f} -> {back}");
                assert!((d.v.transpose() * d.v - Mat3::identity()).norm() < 1e-5);
            }
        }
    }

    #[test]
    #[ignore = "timing, run by hand"]
    fn time_svd() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let ms: Vec<Mat3> = (0..100_000).map(|_| Mat3::identity() + Mat3::from_fn(|_, _| rng.random_range(-0.05..0.05))).collect();
        let t = std::time::Instant::now();
        let mut acc = 0.0;
        for _ in 0..10 {
            for m in &ms {
                acc += svd3(m).sigma[2];
            }
        }
        println!("{:.1} ns per svd ({acc})", t.elapsed().as_secs_f64() * 1e9 / 1e6);
        let mut vs: Vec<Mat3> = ms.iter().map(|m| svd3(m).v).collect();
        let t = std::time::Instant::now();
        for _ in 0..10 {
            for (m, v) in ms.iter().zip(vs.iter_mut()) {
                acc += svd3_warm(m, v, false).sigma[2];
            }
        }
        println!("{:.1} ns per warm svd ({acc})", t.elapsed().as_secs_f64() * 1e9 / 1e6);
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
