//! Turning a closed surface into simulation particles: a jittered lattice of points inside the
//! mesh, with the lattice spacing chosen for a wanted particle count.

use super::{MpmError, Real, Vec3};
use crate::mesh::TriMesh;
use crate::seed;
use parry3d::math::Vector as PVec;
use parry3d::query::PointQuery;
use parry3d::shape::{TriMesh as PMesh, TriMeshFlags};
use rand::Rng;

/// Particles filling a closed mesh.
pub struct Filled {
    /// Particle positions.
    pub positions: Vec<Vec3>,
    /// Rest volume each particle stands for: the mesh volume over the particle count.
    pub particle_volume: f64,
}

/// Fills a watertight, outward-oriented mesh with about `count` particles.
pub fn fill(mesh: &TriMesh, volume: f64, count: usize, seed_value: u64) -> Result<Filled, MpmError> {
    if !(volume > 0.0) || count == 0 {
        return Err(MpmError::Body(format!("cannot fill a body of volume {volume} with {count} particles")));
    }
    let vertices: Vec<PVec> = mesh.vertices.iter().map(|v| PVec::new(v[0] as f32, v[1] as f32, v[2] as f32)).collect();
    let surface = PMesh::with_flags(vertices, mesh.faces.clone(), TriMeshFlags::ORIENTED)
        .map_err(|e| MpmError::Body(format!("mesh unusable for inside tests: {e:?}")))?;
    let (lo, hi) = mesh.bounds().ok_or_else(|| MpmError::Body("empty mesh".into()))?;
    let spacing = (volume / count as f64).cbrt();
    let mut rng = seed::rng(seed_value);
    let cells = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / spacing).ceil() as usize + 1);
    let mut positions = Vec::new();
    for i in 0..cells[0] {
        for j in 0..cells[1] {
            for k in 0..cells[2] {
                let jitter: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.25..0.25));
                let p = [i, j, k].map(|c| c as f64);
                let x: [f64; 3] = std::array::from_fn(|a| lo[a] + (p[a] + 0.5 + jitter[a]) * spacing);
                let q = PVec::new(x[0] as f32, x[1] as f32, x[2] as f32);
                let proj = surface.project_local_point(q, false);
                if proj.is_inside {
                    positions.push(Vec3::new(x[0] as Real, x[1] as Real, x[2] as Real));
                }
            }
        }
    }
    if positions.is_empty() {
        return Err(MpmError::Body("no lattice point fell inside the mesh".into()));
    }
    let particle_volume = volume / positions.len() as f64;
    Ok(Filled { positions, particle_volume })
}

/// Axis-aligned box of particles on a regular lattice, `per_cell` per axis and grid cell.
pub fn lattice_box(lo: [f64; 3], hi: [f64; 3], spacing: f64) -> Filled {
    let n = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / spacing).round() as usize).max(1));
    let mut positions = Vec::with_capacity(n[0] * n[1] * n[2]);
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                let p = [i, j, k];
                positions.push(Vec3::from_fn(|a, _| (lo[a] + (p[a] as f64 + 0.5) * spacing) as Real));
            }
        }
    }
    Filled { positions, particle_volume: spacing.powi(3) }
}
