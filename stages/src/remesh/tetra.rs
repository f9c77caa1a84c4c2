//! Marching tetrahedra on the Freudenthal (Kuhn) split of each grid cube.
//!
//! Each cube is cut into six tetrahedra along its main diagonal, the same way in every cube, so
//! neighbouring cubes agree on the shared face diagonals. Surface vertices live on grid edges
//! and are shared through an edge map: the output is closed and 2-manifold whenever no sample
//! is exactly zero, which we guarantee by nudging zeros to the positive side.

use super::field::Grid;
use crate::mesh::{cross, dot, sub, TriMesh};
use std::collections::HashMap;

/// Corner offsets of the six tetrahedra: paths 000 -> 111 through each axis permutation.
const PERMUTATIONS: [[usize; 3]; 6] = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];

pub fn extract(grid: &Grid) -> TriMesh {
    let [nx, ny, nz] = grid.dims;
    let tiny = (grid.h * 1e-6) as f32;
    let value = |idx: usize| {
        let v = grid.values[idx];
        if v.abs() < tiny {
            if v < 0.0 {
                -tiny
            } else {
                tiny
            }
        } else {
            v
        }
    };
    let mut vertices = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    let mut edge_vertex: HashMap<(usize, usize), u32> = HashMap::new();
    let mut vertex_on = |a: usize, b: usize, vertices: &mut Vec<[f64; 3]>| -> u32 {
        let key = if a < b { (a, b) } else { (b, a) };
        *edge_vertex.entry(key).or_insert_with(|| {
            let (fa, fb) = (value(key.0) as f64, value(key.1) as f64);
            let pa = grid.point_at(key.0);
            let pb = grid.point_at(key.1);
            let t = fa / (fa - fb);
            vertices.push([0, 1, 2].map(|k| pa[k] + t * (pb[k] - pa[k])));
            (vertices.len() - 1) as u32
        })
    };

    for k in 0..nz - 1 {
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let corner = |d: [usize; 3]| grid.index(i + d[0], j + d[1], k + d[2]);
                let corners: [usize; 8] = std::array::from_fn(|c| corner([c & 1, (c >> 1) & 1, c >> 2]));
                let inside = corners.map(|c| value(c) < 0.0);
                if inside.iter().all(|&x| x) || inside.iter().all(|&x| !x) {
                    continue;
                }
                for perm in PERMUTATIONS {
                    let mut d = [0usize; 3];
                    let mut tet = [corner(d); 4];
                    for (step, &axis) in perm.iter().enumerate() {
                        d[axis] = 1;
                        tet[step + 1] = corner(d);
                    }
                    polygonize(grid, &tet, &value, &mut vertices, &mut faces, &mut vertex_on);
                }
            }
        }
    }
    TriMesh { vertices, faces }
}

fn polygonize(
    grid: &Grid,
    tet: &[usize; 4],
    value: &impl Fn(usize) -> f32,
    vertices: &mut Vec<[f64; 3]>,
    faces: &mut Vec<[u32; 3]>,
    vertex_on: &mut impl FnMut(usize, usize, &mut Vec<[f64; 3]>) -> u32,
) {
    let ins: Vec<usize> = tet.iter().copied().filter(|&c| value(c) < 0.0).collect();
    let outs: Vec<usize> = tet.iter().copied().filter(|&c| value(c) >= 0.0).collect();
    // Orientation comes from the grid corners, not from the cut's own vertices: those can lie
    // close to a corner, where a triangle's computed normal is ill-conditioned, and one wrongly
    // flipped face would make the surface non-manifold. The signed volume of a corner
    // tetrahedron is exact up to rounding of h^3 / 6, whatever the cut positions.
    let corner_volume = |a: usize, b: usize, c: usize, d: usize| {
        let o = grid.point_at(a);
        dot(sub(grid.point_at(b), o), cross(sub(grid.point_at(c), o), sub(grid.point_at(d), o)))
    };
    let mut emit = |tri: [u32; 3], keep: bool| faces.push(if keep { tri } else { [tri[0], tri[2], tri[1]] });
    match ins.len() {
        1 | 3 => {
            let (apex, others) = if ins.len() == 1 { (ins[0], &outs) } else { (outs[0], &ins) };
            let tri = [0, 1, 2].map(|n| vertex_on(apex, others[n], vertices));
            // Cut vertex n is apex + t_n (corner_n - apex) with t_n in (0, 1), so the triangle
            // seen from the apex turns the way its three corners do; its normal points away
            // from an inside apex and towards an outside one.
            let away_from_apex = corner_volume(apex, others[0], others[1], others[2]) > 0.0;
            emit(tri, away_from_apex == (ins.len() == 1));
        }
        2 => {
            // The cut is a quad: in0-out0, in0-out1, in1-out1, in1-out0, split along one diagonal.
            let q = [
                vertex_on(ins[0], outs[0], vertices),
                vertex_on(ins[0], outs[1], vertices),
                vertex_on(ins[1], outs[1], vertices),
                vertex_on(ins[1], outs[0], vertices),
            ];
            // This order faces the outside corners exactly when (in0, in1, out0, out1) is a
            // positively oriented tetrahedron (checked on a unit corner tetrahedron; it holds
            // for any cut positions along the edges by continuity).
            let keep = corner_volume(ins[0], ins[1], outs[0], outs[1]) > 0.0;
            emit([q[0], q[1], q[2]], keep);
            emit([q[0], q[2], q[3]], keep);
        }
        _ => {}
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::seed;
    use rand::Rng;

    /// A closed, consistently oriented surface uses each directed edge once and its reverse once.
    pub(crate) fn closed_and_oriented(m: &TriMesh) -> bool {
        let mut uses: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &m.faces {
            for e in 0..3 {
                *uses.entry((t[e], t[(e + 1) % 3])).or_default() += 1;
            }
        }
        uses.iter().all(|(&(a, b), &n)| n == 1 && uses.get(&(b, a)) == Some(&1))
    }

    #[test]
    fn cuts_next_to_grid_corners_keep_the_surface_closed_and_oriented() {
        // A ball whose field is, at a third of the samples, within a hair of zero: their cut
        // vertices sit almost on the grid corners, where a triangle's computed normal would be
        // ill-conditioned; the orientation from the corners does not depend on it.
        let mut rng = seed::rng(7);
        let hairs: Vec<bool> = (0..30_000).map(|_| rng.random::<f64>() < 0.33).collect();
        let grid = Grid::sample([0.0; 3], [1.0; 3], 0.05, |p| {
            let r = ((p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2) + (p[2] - 0.5).powi(2)).sqrt() - 0.3;
            let cell = ((p[0] * 20.0 + 2.5) as usize * 31 + (p[1] * 20.0 + 2.5) as usize) * 31 + (p[2] * 20.0 + 2.5) as usize;
            if hairs[cell % hairs.len()] {
                r.signum() * 1e-12
            } else {
                r
            }
        });
        let m = extract(&grid);
        assert!(m.faces.len() > 500, "{} faces", m.faces.len());
        assert!(closed_and_oriented(&m));
        assert!(crate::mass::mass_properties(&m).volume > 0.0, "the surface faces outward");
    }
}
