//! Constitutive model: fixed-corotated elasticity (Stomakhin et al. 2012) with an optional
//! von Mises plasticity return mapping on the Hencky strain, the usual plasticine model of
//! PlasticineLab and SoftMAC.

use super::svd::Svd;
use super::{Mat3, Real, Vec3};
use crate::params::{require, ParamError};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
/// A deformable material: elastic, or plastic (von Mises) when it has a yield stress.
pub struct Material {
    /// Young's modulus (Pa in the simulation's units).
    pub youngs: f64,
    /// Poisson's ratio.
    pub poisson: f64,
    /// Mass per unit volume.
    pub density: f64,
    /// Von Mises yield stress; `None` is purely elastic.
    pub yield_stress: Option<f64>,
}

impl Material {
    /// Checks the material's constants; the error names the field.
    pub fn validate(&self) -> Result<(), ParamError> {
        require(self.youngs.is_finite() && self.youngs > 0.0, "youngs", || {
            format!("Young's modulus must be positive, got {}", self.youngs)
        })?;
        require(self.poisson > -1.0 && self.poisson < 0.5, "poisson", || {
            format!("Poisson ratio must lie in (-1, 0.5), got {}", self.poisson)
        })?;
        require(self.density.is_finite() && self.density > 0.0, "density", || format!("density must be positive, got {}", self.density))?;
        match self.yield_stress {
            Some(y) => require(y.is_finite() && y > 0.0, "yield_stress", || format!("yield stress must be positive, got {y}")),
            None => Ok(()),
        }
    }

    /// Lame parameters (mu, lambda).
    pub(crate) fn lame(&self) -> (f64, f64) {
        let (e, nu) = (self.youngs, self.poisson);
        (e / (2.0 * (1.0 + nu)), e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)))
    }

    /// Speed of the fastest (pressure) wave, which bounds the explicit time step.
    pub(crate) fn wave_speed(&self) -> f64 {
        let (mu, lambda) = self.lame();
        ((lambda + 2.0 * mu) / self.density).sqrt()
    }

    /// Largest stable explicit step on cells of size dx: the CFL condition dt <= cfl dx / c.
    pub fn max_dt(&self, dx: f64, cfl: f64) -> f64 {
        cfl * dx / self.wave_speed()
    }
}

/// The per-step constants the particle loop needs, in simulation precision.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Constitutive {
    mu: Real,
    lambda: Real,
    /// Yield radius on the deviatoric Hencky strain, tau_y / (2 mu).
    yield_strain: Option<Real>,
}

impl Constitutive {
    pub fn new(m: &Material) -> Self {
        let (mu, lambda) = m.lame();
        Constitutive { mu: mu as Real, lambda: lambda as Real, yield_strain: m.yield_stress.map(|y| (y / (2.0 * mu)) as Real) }
    }

    /// Projects a trial deformation gradient back onto the yield surface (plastic flow keeps
    /// volume: only the deviatoric part of the log strain shrinks). Returns the new F and its
    /// decomposition, or `None` inside the yield surface.
    #[inline(always)]
    pub(crate) fn plastic_projection(&self, svd: &Svd) -> Option<(Mat3, Svd)> {
        let radius = self.yield_strain?;
        // Inverted or crushed particles have no log strain; clamp them before taking logs.
        let sigma = svd.sigma.map(|s| s.max(1e-4));
        let eps = sigma.map(|s| s.ln());
        let mean = eps.sum() / 3.0;
        let dev = eps - Vec3::repeat(mean);
        let norm = dev.norm();
        if norm <= radius {
            return None;
        }
        let eps = eps - dev * ((norm - radius) / norm);
        let projected = Svd { sigma: eps.map(|e| e.exp()), ..*svd };
        Some((projected.u * Mat3::from_diagonal(&projected.sigma) * projected.v.transpose(), projected))
    }

    /// Kirchhoff stress tau = P F^T = 2 mu (F - R) F^T + lambda (J - 1) J I.
    #[inline(always)]
    pub(crate) fn kirchhoff(&self, f: &Mat3, svd: &Svd) -> Mat3 {
        let r = svd.u * svd.v.transpose();
        let j = svd.sigma.product();
        (f - r) * f.transpose() * (2.0 * self.mu) + Mat3::identity() * (self.lambda * (j - 1.0) * j)
    }
}
