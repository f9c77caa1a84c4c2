//! Consistent winding for closed meshes whose only fault is the direction of some faces: each
//! connected piece is wound like its first face across every edge, then turned so that it
//! encloses positive volume. Such a mesh is then kept exactly instead of being rebuilt.

use crate::mesh::TriMesh;
use std::collections::{HashMap, VecDeque};

/// The mesh with every face wound consistently and each piece facing out, and how many faces
/// were flipped; `None` when it is not a closed edge-manifold (an edge without exactly two
/// faces) or cannot be oriented at all (a Möbius-like piece).
pub(crate) fn orient_consistently(mesh: &TriMesh) -> Option<(TriMesh, usize)> {
    let faces = &mesh.faces;
    // Each undirected edge and the (face, edge slot) pairs that use it.
    let mut edges: HashMap<(u32, u32), Vec<(usize, usize)>> = HashMap::new();
    for (f, tri) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            edges.entry((a.min(b), a.max(b))).or_default().push((f, k));
        }
    }
    if edges.values().any(|users| users.len() != 2) {
        return None;
    }
    // flip[f]: whether face f is reversed; None until its piece is reached.
    let mut flip: Vec<Option<bool>> = vec![None; faces.len()];
    let mut piece_of = vec![usize::MAX; faces.len()];
    let mut pieces = 0;
    for seed in 0..faces.len() {
        if flip[seed].is_some() {
            continue;
        }
        flip[seed] = Some(false);
        piece_of[seed] = pieces;
        let mut queue = VecDeque::from([seed]);
        while let Some(f) = queue.pop_front() {
            let tri = faces[f];
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let key = (a.min(b), a.max(b));
                let &(g, slot) = edges[&key].iter().find(|(g, _)| *g != f)?;
                // Face f as it will be written runs a->b (or b->a when flipped); a consistent
                // neighbour runs the other way.
                let f_forward = (a < b) != flip[f].unwrap();
                let other = faces[g];
                let g_forward_raw = other[slot] < other[(slot + 1) % 3];
                let want_flip = g_forward_raw == f_forward;
                match flip[g] {
                    None => {
                        flip[g] = Some(want_flip);
                        piece_of[g] = pieces;
                        queue.push_back(g);
                    }
                    Some(have) if have != want_flip => return None,
                    Some(_) => {}
                }
            }
        }
        pieces += 1;
    }
    let mut oriented: Vec<[u32; 3]> = faces.iter().zip(&flip).map(|(t, fl)| if fl.unwrap() { [t[0], t[2], t[1]] } else { *t }).collect();
    // Each piece encloses positive volume (the signed volume of its tetrahedra fan).
    let mut volume = vec![0.0; pieces];
    for (f, t) in oriented.iter().enumerate() {
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
        volume[piece_of[f]] += crate::mesh::dot(a, crate::mesh::cross(b, c)) / 6.0;
    }
    for (f, t) in oriented.iter_mut().enumerate() {
        if volume[piece_of[f]] < 0.0 {
            *t = [t[0], t[2], t[1]];
        }
    }
    let flipped = faces.iter().zip(&oriented).filter(|(a, b)| a != b).count();
    Some((TriMesh { vertices: mesh.vertices.clone(), faces: oriented }, flipped))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> TriMesh {
        let v: Vec<[f64; 3]> = (0..8).map(|i| [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64]).collect();
        let f = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriMesh { vertices: v, faces: f }
    }

    fn signed_volume(m: &TriMesh) -> f64 {
        m.faces
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| m.vertices[i as usize]);
                crate::mesh::dot(a, crate::mesh::cross(b, c)) / 6.0
            })
            .sum()
    }

    #[test]
    fn every_other_face_flipped_comes_back_as_the_outward_cube() {
        let good = cube();
        assert!((signed_volume(&good) - 1.0).abs() < 1e-12);
        let mut bad = good.clone();
        for (i, t) in bad.faces.iter_mut().enumerate() {
            if i % 2 == 1 {
                *t = [t[0], t[2], t[1]];
            }
        }
        let (fixed, flipped) = orient_consistently(&bad).unwrap();
        assert_eq!(flipped, 6);
        assert_eq!(fixed.faces, good.faces);
        // Inside out as a whole: every face turns.
        let inverted = TriMesh { vertices: good.vertices.clone(), faces: good.faces.iter().map(|t| [t[0], t[2], t[1]]).collect() };
        let (fixed, flipped) = orient_consistently(&inverted).unwrap();
        assert_eq!((flipped, fixed.faces), (12, good.faces));
    }

    #[test]
    fn open_meshes_are_left_to_the_rebuild() {
        let mut open = cube();
        open.faces.pop();
        assert!(orient_consistently(&open).is_none());
    }
}
