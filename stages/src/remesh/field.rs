//! A sampled scalar field on a regular grid, and the field that turns any triangle soup into a
//! solid: the outer offset surface of the input, found by flood-filling the outside.

use crate::deadline::{Deadline, TimedOut};
use crate::mesh::{add, dot, scale, sub, TriMesh, Vec3};
use rayon::prelude::*;
use std::collections::VecDeque;

/// Values at the points `origin + h * (i, j, k)`; negative inside, positive outside.
#[derive(Clone, Debug)]
pub(crate) struct Grid {
    pub origin: Vec3,
    pub h: f64,
    pub(crate) dims: [usize; 3],
    pub values: Vec<f32>,
}

impl Grid {
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }
    pub fn point(&self, i: usize, j: usize, k: usize) -> Vec3 {
        add(self.origin, [i as f64 * self.h, j as f64 * self.h, k as f64 * self.h])
    }
    pub fn coords(&self, idx: usize) -> (usize, usize, usize) {
        coords(self.dims, idx)
    }
    /// Position of the sample with flat index `idx`.
    pub(crate) fn point_at(&self, idx: usize) -> Vec3 {
        let (i, j, k) = self.coords(idx);
        self.point(i, j, k)
    }

    /// A grid covering `[lo, hi]` plus `pad` cells on every side.
    pub(crate) fn covering(lo: Vec3, hi: Vec3, h: f64, pad: usize) -> Grid {
        let dims = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / h).ceil() as usize + 1 + 2 * pad);
        let origin = [0, 1, 2].map(|k| lo[k] - pad as f64 * h);
        Grid { origin, h, dims, values: vec![0.0; dims[0] * dims[1] * dims[2]] }
    }

    /// Sample an analytic signed distance (negative inside).
    pub fn sample(lo: Vec3, hi: Vec3, h: f64, sdf: impl Fn(Vec3) -> f64 + Sync) -> Grid {
        let mut g = Grid::covering(lo, hi, h, 2);
        let (origin, dims) = (g.origin, g.dims);
        g.values.par_iter_mut().enumerate().for_each(|(idx, v)| {
            let (i, j, k) = coords(dims, idx);
            *v = sdf(add(origin, [i as f64 * h, j as f64 * h, k as f64 * h])) as f32;
        });
        g
    }
}

fn coords(dims: [usize; 3], idx: usize) -> (usize, usize, usize) {
    (idx % dims[0], (idx / dims[0]) % dims[1], idx / (dims[0] * dims[1]))
}

/// Distance from `p` to the triangle `(a, b, c)` (Ericson, Real-Time Collision Detection 5.1.5).
pub fn point_triangle_distance(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> f64 {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    let closest = if d1 <= 0.0 && d2 <= 0.0 {
        a
    } else {
        let bp = sub(p, b);
        let d3 = dot(ab, bp);
        let d4 = dot(ac, bp);
        if d3 >= 0.0 && d4 <= d3 {
            b
        } else {
            let vc = d1 * d4 - d3 * d2;
            if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
                add(a, scale(ab, d1 / (d1 - d3)))
            } else {
                let cp = sub(p, c);
                let d5 = dot(ab, cp);
                let d6 = dot(ac, cp);
                if d6 >= 0.0 && d5 <= d6 {
                    c
                } else {
                    let vb = d5 * d2 - d1 * d6;
                    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
                        add(a, scale(ac, d2 / (d2 - d6)))
                    } else {
                        let va = d3 * d6 - d5 * d4;
                        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
                            add(b, scale(sub(c, b), (d4 - d3) / ((d4 - d3) + (d5 - d6))))
                        } else {
                            let denom = 1.0 / (va + vb + vc);
                            add(a, add(scale(ab, vb * denom), scale(ac, vc * denom)))
                        }
                    }
                }
            }
        }
    };
    let d = sub(p, closest);
    dot(d, d).sqrt()
}

/// Unsigned distance to the triangles, exact at samples within `band` of them and `band`
/// everywhere else, on a grid covering the mesh with room for the band.
pub(crate) fn unsigned_band(mesh: &TriMesh, h: f64, band: f64) -> Grid {
    unsigned_band_aligned(mesh, h, band, 1)
}

/// [`unsigned_band`] on a grid whose sample counts are one more than a multiple of `step`, so
/// the coarser grids of every `step`-th sample (which the winding field interpolates from)
/// reach every face of the box.
fn unsigned_band_aligned(mesh: &TriMesh, h: f64, band: f64, step: usize) -> Grid {
    let (lo, hi) = mesh.bounds().expect("validated meshes have vertices");
    let pad = (band / h).ceil() as usize + 1;
    let mut grid = Grid::covering(lo, hi, h, pad);
    for n in &mut grid.dims {
        *n = (*n - 1).div_ceil(step) * step + 1;
    }
    grid.values = vec![0.0; grid.dims.iter().product()];
    let [nx, ny, nz] = grid.dims;
    let far = band as f32;

    // Exact distances in the band, computed slab by slab (z) in parallel: each slab only looks
    // at triangles whose padded bounds reach it, so the result does not depend on threads.
    let tri_bounds: Vec<(Vec3, Vec3)> = (0..mesh.faces.len())
        .map(|f| {
            let [a, b, c] = mesh.triangle(f);
            let lo = [0, 1, 2].map(|k| a[k].min(b[k]).min(c[k]) - band);
            let hi = [0, 1, 2].map(|k| a[k].max(b[k]).max(c[k]) + band);
            (lo, hi)
        })
        .collect();
    let mut by_slab: Vec<Vec<u32>> = vec![Vec::new(); nz];
    for (f, (tlo, thi)) in tri_bounds.iter().enumerate() {
        let k0 = (((tlo[2] - grid.origin[2]) / h).floor().max(0.0)) as usize;
        let k1 = ((((thi[2] - grid.origin[2]) / h).ceil()) as usize).min(nz - 1);
        for slab in &mut by_slab[k0..=k1] {
            slab.push(f as u32);
        }
    }
    let origin = grid.origin;
    grid.values.par_chunks_mut(nx * ny).enumerate().for_each(|(k, slab)| {
        slab.fill(far);
        let z = origin[2] + k as f64 * h;
        for &f in &by_slab[k] {
            let (tlo, thi) = tri_bounds[f as usize];
            let [a, b, c] = mesh.triangle(f as usize);
            // A sphere around the triangle bounds its distance from below: where that bound is
            // no nearer than the sample's current value, the exact distance cannot lower it.
            // Most samples of the band are reached by several triangles, so this skips most
            // exact evaluations without changing a value.
            let centre = [0, 1, 2].map(|k| (a[k] + b[k] + c[k]) / 3.0);
            let radius = [a, b, c].iter().map(|v| dot(sub(*v, centre), sub(*v, centre))).fold(0.0, f64::max).sqrt();
            let i0 = ((tlo[0] - origin[0]) / h).floor().max(0.0) as usize;
            let i1 = (((thi[0] - origin[0]) / h).ceil() as usize).min(nx - 1);
            let j0 = ((tlo[1] - origin[1]) / h).floor().max(0.0) as usize;
            let j1 = (((thi[1] - origin[1]) / h).ceil() as usize).min(ny - 1);
            // Only points within `band` of the triangle's plane can be within `band` of it:
            // along x the plane distance is linear, so each row needs just an interval.
            let n = crate::mesh::normalized(crate::mesh::cross(sub(b, a), sub(c, a)));
            for j in j0..=j1 {
                let y = origin[1] + j as f64 * h;
                let (mut r0, mut r1) = (i0, i1);
                if n[0].abs() > 1e-9 {
                    // n.(p - a) = n0 (x - a0) + rest; |.| <= band  =>  x in [xa, xb].
                    let rest = n[1] * (y - a[1]) + n[2] * (z - a[2]);
                    let xa = a[0] + (-band - rest) / n[0];
                    let xb = a[0] + (band - rest) / n[0];
                    let (xl, xh) = (xa.min(xb), xa.max(xb));
                    r0 = r0.max(((xl - origin[0]) / h).floor().max(0.0) as usize);
                    r1 = r1.min(((xh - origin[0]) / h).ceil().max(0.0) as usize);
                }
                if r0 > r1 {
                    continue;
                }
                // The row's squared distance from the sphere's centre, but for x.
                let off_row = (y - centre[1]).powi(2) + (z - centre[2]).powi(2);
                if off_row.sqrt() - radius >= band {
                    continue;
                }
                // Along the row the plane distance is linear in x.
                let plane_at = |x: f64| n[0] * (x - a[0]) + n[1] * (y - a[1]) + n[2] * (z - a[2]);
                for i in r0..=r1 {
                    let p = [origin[0] + i as f64 * h, y, z];
                    let v = &mut slab[j * nx + i];
                    // Two lower bounds on the distance, from the sphere (squared, so without a
                    // root: sqrt(D) - r >= v <=> D >= (v + r)^2) and from the plane.
                    let reach = *v as f64 + radius;
                    if off_row + (p[0] - centre[0]).powi(2) >= reach * reach || plane_at(p[0]).abs() >= *v as f64 {
                        continue;
                    }
                    let d = point_triangle_distance(p, a, b, c) as f32;
                    if d < *v {
                        *v = d;
                    }
                }
            }
        }
    });
    grid
}

/// Build the solid field of an arbitrary mesh in the unit box.
///
/// 1. Unsigned distance to the triangles, exact within a narrow band of `band` cells.
/// 2. Flood fill from the grid boundary through points farther than `offset` from the input:
///    everything reached is outside. A surface crossing between two neighbouring points is at
///    most h/2 from one of them, so any `offset >= h/2` seals closed inputs, and holes narrower
///    than about `2 * offset` close up.
/// 3. Field = distance - offset where reached (positive), negative elsewhere, so its zero set is
///    the outer `offset`-surface of the input: closed and oriented by construction.
pub(crate) fn solid_field(mesh: &TriMesh, h: f64, offset: f64) -> Grid {
    solid_field_counting(mesh, h, offset).0
}

/// [`solid_field`], also returning how many grid points lie deeper inside than the offset: zero
/// means the input enclosed nothing (a sheet, a soup, or an open mesh the fill leaked into).
pub(crate) fn solid_field_counting(mesh: &TriMesh, h: f64, offset: f64) -> (Grid, usize) {
    let mut grid = unsigned_band(mesh, h, offset + 2.0 * h);
    let [nx, ny, nz] = grid.dims;

    // Flood fill the outside (6-connected) from the whole boundary of the grid.
    let off = offset as f32;
    let mut outside = vec![false; grid.values.len()];
    let mut queue = VecDeque::new();
    for idx in 0..grid.values.len() {
        let (i, j, k) = grid.coords(idx);
        let on_boundary = i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1;
        if on_boundary && grid.values[idx] > off {
            outside[idx] = true;
            queue.push_back(idx);
        }
    }
    while let Some(idx) = queue.pop_front() {
        let (i, j, k) = grid.coords(idx);
        let mut visit = |n: usize| {
            if !outside[n] && grid.values[n] > off {
                outside[n] = true;
                queue.push_back(n);
            }
        };
        if i > 0 {
            visit(idx - 1);
        }
        if i + 1 < nx {
            visit(idx + 1);
        }
        if j > 0 {
            visit(idx - nx);
        }
        if j + 1 < ny {
            visit(idx + nx);
        }
        if k > 0 {
            visit(idx - nx * ny);
        }
        if k + 1 < nz {
            visit(idx + nx * ny);
        }
    }
    let mut interior = 0;
    for (v, &out) in grid.values.iter_mut().zip(&outside) {
        // Outside, and cells within the offset of the surface, keep the shifted distance.
        *v = if out || *v <= off {
            *v - off
        } else {
            interior += 1;
            -*v
        };
    }
    (grid, interior)
}

/// A sample is interpolated from coarser corners when the triangle-free ball around it is this
/// much larger than the distance to its farthest corner (a margin for the f32 distances).
const BALL_MARGIN: f32 = 1.05;

/// The solid field of an arbitrary mesh from its generalized winding number: a sample is inside
/// where `|w| > 1/2`, and the field is its distance to the input, negative inside, minus
/// `offset`. Unlike the flood fill this does not leak through holes, so an open scan is closed
/// over its holes instead of being inflated or hollowed out, and a closed input comes back on its
/// own surface.
///
/// The winding number is exact (up to the far-field approximation) on the grid of every fourth
/// sample, then filled in two levels: a sample of the grid of every second sample, then any
/// other sample, takes the mean of the corners of its cell on the coarser grid when every corner
/// is farther from the input than half the cell's diagonal. Such a cell holds no surface (each
/// of its points is within half a diagonal of a corner), and off the surface the winding number
/// is harmonic (smooth), so interpolation cannot flip a sign there. The same holds for a sample
/// whose own distance to the input exceeds its distance to the farthest corner it averages: the
/// triangle-free ball around it holds all of them. Only the samples within about a cell of the
/// input are exact. Far from the input, that is most of the grid, this costs a small fraction
/// of the queries.
///
/// Returns the field and how many samples lie inside deeper than one cell: zero means the input
/// encloses nothing (a sheet or a soup of sheets), which needs the shell route.
pub(crate) fn winding_field(mesh: &TriMesh, h: f64, offset: f64, deadline: Deadline) -> Result<(Grid, usize), TimedOut> {
    // Distances are exact up to the coarse cell's half diagonal (2 sqrt 3 cells) and beyond.
    let band = (3.6 * h).max(offset + 2.0 * h);
    let mut grid = unsigned_band_aligned(mesh, h, band, 4);
    deadline.check()?;
    let tree = super::winding::WindingTree::new(mesh);
    let dims = grid.dims;
    let origin = grid.origin;
    let point = |(i, j, k): (usize, usize, usize)| add(origin, [i as f64 * h, j as f64 * h, k as f64 * h]);
    let on = |step: usize, (i, j, k): (usize, usize, usize)| i.is_multiple_of(step) && j.is_multiple_of(step) && k.is_multiple_of(step);
    let mut winding: Vec<f32> = vec![f32::NAN; grid.values.len()];
    let exact: Vec<(usize, f32)> = (0..winding.len())
        .into_par_iter()
        .filter(|&idx| on(4, coords(dims, idx)))
        // Past the deadline the remaining samples are skipped (left NaN) and the field is given up.
        .map(|idx| (idx, if deadline.passed() { f32::NAN } else { tree.winding_number(point(coords(dims, idx))) as f32 }))
        .collect();
    deadline.check()?;
    for (idx, w) in exact {
        winding[idx] = w;
    }
    for (coarse, fine) in [(4, 2), (2, 1)] {
        let half_diagonal = (3f64.sqrt() * (coarse as f64) * h / 2.0) as f32;
        let distances = &grid.values;
        let known = &winding;
        let filled: Vec<(usize, f32)> = (0..known.len())
            .into_par_iter()
            .filter(|&idx| known[idx].is_nan() && on(fine, coords(dims, idx)))
            .map(|idx| {
                let (i, j, k) = coords(dims, idx);
                let span = |n: usize| if n.is_multiple_of(coarse) { vec![n] } else { vec![n - n % coarse, n - n % coarse + coarse] };
                let (si, sj, sk) = (span(i), span(j), span(k));
                let (mut sum, mut count, mut clear) = (0.0, 0.0, true);
                for &kk in &sk {
                    for &jj in &sj {
                        for &ii in &si {
                            let corner = (kk * dims[1] + jj) * dims[0] + ii;
                            clear &= distances[corner] > half_diagonal;
                            sum += known[corner];
                            count += 1.0;
                        }
                    }
                }
                // Also smooth there: the ball around the sample that holds no triangle (its
                // radius is the sample's own distance) reaches every corner averaged. Those lie
                // half a coarse cell away along each axis where the sample is between corners.
                let axes = [&si, &sj, &sk].iter().filter(|s| s.len() == 2).count() as f32;
                let reach = axes.sqrt() * (coarse as f32) * (h as f32) / 2.0;
                clear |= distances[idx] > reach * BALL_MARGIN;
                let w = if clear || deadline.passed() { sum / count } else { tree.winding_number(point((i, j, k))) as f32 };
                (idx, w)
            })
            .collect();
        deadline.check()?;
        for (idx, w) in filled {
            winding[idx] = w;
        }
    }
    let (off, deep) = (offset as f32, h as f32);
    let mut interior = 0;
    // Beside a soup's outermost faces the winding number can pass 1/2 just outside the input's
    // bounds, up to the grid's edge: the grid's outer layer counts as outside, so the box
    // closes the surface there instead of leaving it open.
    let on_edge = |(i, j, k): (usize, usize, usize)| i == 0 || j == 0 || k == 0 || i + 1 == dims[0] || j + 1 == dims[1] || k + 1 == dims[2];
    for (idx, (v, w)) in grid.values.iter_mut().zip(&winding).enumerate() {
        let inside = w.abs() > 0.5 && !on_edge(coords(dims, idx));
        if inside && *v > deep {
            interior += 1;
        }
        *v = if inside { -*v } else { *v } - off;
    }
    Ok((grid, interior))
}
