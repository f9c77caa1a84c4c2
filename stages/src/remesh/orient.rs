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

/// The best-effort version for meshes that are not closed (open scans, soups), given welded
/// vertices: faces are wound like their neighbours across every edge shared by exactly two faces
/// (other edges do not propagate, and a face that disagrees with an already wound neighbour
/// keeps its first assignment). Each piece then keeps the winding most of its area had; where
/// the vote is close (faces stored with random winding), it is turned to enclose positive volume
/// about its own centroid. The winding number sums orientations, so a scan whose faces were
/// stored with mixed winding would otherwise read as half inside everywhere.
pub(crate) fn orient_loosely(mesh: &TriMesh) -> TriMesh {
    /// A piece's own winding wins when it covers this much more of its area than the opposite.
    const CLEAR_VOTE: f64 = 0.2;
    let faces = &mesh.faces;
    let mut edges: HashMap<(u32, u32), Vec<(usize, usize)>> = HashMap::new();
    for (f, tri) in faces.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            edges.entry((a.min(b), a.max(b))).or_default().push((f, k));
        }
    }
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
                let users = &edges[&(a.min(b), a.max(b))];
                if users.len() != 2 {
                    continue;
                }
                let &(g, slot) = users.iter().find(|(g, _)| *g != f).unwrap_or(&users[0]);
                if g == f || flip[g].is_some() {
                    continue;
                }
                let f_forward = (a < b) != flip[f].unwrap_or(false);
                let other = faces[g];
                flip[g] = Some((other[slot] < other[(slot + 1) % 3]) == f_forward);
                piece_of[g] = pieces;
                queue.push_back(g);
            }
        }
        pieces += 1;
    }
    // Each piece is now consistent with its first face. Most scans are wound consistently and
    // only open, so a piece keeps the winding most of its area already had; only where the vote
    // is close (faces stored with random winding) does geometry decide, below.
    let mut vote = vec![(0.0, 0.0); pieces];
    for (f, fl) in flip.iter().enumerate() {
        let v = &mut vote[piece_of[f]];
        if fl.unwrap_or(false) {
            v.1 += mesh.face_area(f);
        } else {
            v.0 += mesh.face_area(f);
        }
    }
    let decided: Vec<Option<bool>> = vote
        .iter()
        .map(|&(kept, turned): &(f64, f64)| {
            let margin = (kept - turned).abs();
            (margin > CLEAR_VOTE * (kept + turned)).then_some(turned > kept)
        })
        .collect();
    for (f, fl) in flip.iter_mut().enumerate() {
        if decided[piece_of[f]] == Some(true) {
            *fl = fl.map(|x| !x);
        }
    }
    let mut oriented: Vec<[u32; 3]> =
        faces.iter().zip(&flip).map(|(t, fl)| if fl.unwrap_or(false) { [t[0], t[2], t[1]] } else { *t }).collect();
    // Signed volume of each piece about its centroid (an open piece has no exact volume, but the
    // sign of this one says which way most of it faces).
    let mut centroid = vec![([0.0; 3], 0usize); pieces];
    for (f, t) in oriented.iter().enumerate() {
        for &i in t {
            let c = &mut centroid[piece_of[f]];
            c.0 = crate::mesh::add(c.0, mesh.vertices[i as usize]);
            c.1 += 1;
        }
    }
    let mut volume = vec![0.0; pieces];
    for (f, t) in oriented.iter().enumerate() {
        let (sum, n) = centroid[piece_of[f]];
        let o = crate::mesh::scale(sum, 1.0 / n as f64);
        let [a, b, c] = t.map(|i| crate::mesh::sub(mesh.vertices[i as usize], o));
        volume[piece_of[f]] += crate::mesh::dot(a, crate::mesh::cross(b, c));
    }
    for (f, t) in oriented.iter_mut().enumerate() {
        if decided[piece_of[f]].is_none() && volume[piece_of[f]] < 0.0 {
            *t = [t[0], t[2], t[1]];
        }
    }
    TriMesh { vertices: mesh.vertices.clone(), faces: oriented }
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

    #[test]
    fn an_open_box_with_mixed_winding_is_wound_outward() {
        let good = cube();
        let mut open = good.clone();
        open.faces.pop();
        let mut bad = open.clone();
        for (i, t) in bad.faces.iter_mut().enumerate() {
            if i % 3 == 0 {
                *t = [t[0], t[2], t[1]];
            }
        }
        assert_eq!(orient_loosely(&bad).faces, open.faces);
    }
}
