//! The workspace sample whose fingertips lie nearest given targets: a k-d tree over the
//! fingertip centres of one finger group (one or more of its tips, concatenated), so that
//! seating, which asks this hundreds of times per palm pose it considers, does not scan every
//! sample. The answer is exactly the scan's (same sum, same order, ties to the lowest index).

use nalgebra::Point3;

/// Samples per leaf: below this a scan beats descending further.
const LEAF: usize = 8;

/// A k-d tree over `dim`-dimensional points (3 per fingertip).
pub(crate) struct SampleTree {
    dim: usize,
    /// Point coordinates, `dim` per sample, in sample order.
    coords: Vec<f64>,
    nodes: Vec<Node>,
    /// Sample indices, permuted so that every node's samples are contiguous.
    order: Vec<u32>,
}

enum Node {
    /// Samples `order[start..end]`.
    Leaf { start: usize, end: usize },
    /// Samples with `coords[axis] < split` went to `below`, the rest to `above`.
    Split { axis: usize, split: f64, below: usize, above: usize },
}

impl SampleTree {
    /// The tree over `points[i]` (each `dim` long) for every sample i.
    pub(crate) fn new(dim: usize, points: impl Iterator<Item = Vec<f64>>) -> SampleTree {
        let coords: Vec<f64> = points
            .flat_map(|p| {
                debug_assert_eq!(p.len(), dim);
                p
            })
            .collect();
        let n = coords.len() / dim.max(1);
        let mut tree = SampleTree { dim, coords, nodes: Vec::new(), order: (0..n as u32).collect() };
        if n > 0 {
            tree.build(0, n);
        }
        tree
    }

    fn at(&self, i: u32, axis: usize) -> f64 {
        self.coords[i as usize * self.dim + axis]
    }

    /// Builds the node over `order[start..end]` and returns its index.
    fn build(&mut self, start: usize, end: usize) -> usize {
        let id = self.nodes.len();
        self.nodes.push(Node::Leaf { start, end });
        if end - start <= LEAF {
            return id;
        }
        // Split the widest axis at its median sample.
        let axis = (0..self.dim)
            .map(|a| {
                let (lo, hi) = self.order[start..end]
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &i| (lo.min(self.at(i, a)), hi.max(self.at(i, a))));
                (a, hi - lo)
            })
            .max_by(|x, y| x.1.total_cmp(&y.1).then(y.0.cmp(&x.0)))
            .map_or(0, |(a, _)| a);
        let mid = (start + end) / 2;
        let coords = &self.coords;
        let dim = self.dim;
        self.order[start..end]
            .select_nth_unstable_by(mid - start, |&a, &b| coords[a as usize * dim + axis].total_cmp(&coords[b as usize * dim + axis]));
        let split = self.at(self.order[mid], axis);
        // Everything before `mid` is <= split and everything from it on >= split; samples equal
        // to the split may sit on either side, which the search allows for (it never prunes
        // the far side of a plane the query lies on).
        let below = self.build(start, mid);
        let above = self.build(mid, end);
        self.nodes[id] = Node::Split { axis, split, below, above };
        id
    }

    /// The sample minimising `miss` (its squared distance to the query, which `query` states
    /// coordinate by coordinate), with that value; ties go to the lowest sample index.
    /// `miss(i)` must be at least `(query[a] - coordinate a of sample i)^2` for every axis a,
    /// as a sum of squared coordinate differences is.
    pub(crate) fn nearest(&self, query: &[f64], miss: impl Fn(usize) -> f64) -> Option<(usize, f64)> {
        if self.order.is_empty() {
            return None;
        }
        let mut best = (f64::INFINITY, usize::MAX);
        self.search(0, query, &miss, &mut best);
        // Nothing finite (NaN targets): the caller scans.
        (best.1 != usize::MAX).then_some((best.1, best.0))
    }

    fn search(&self, node: usize, query: &[f64], miss: &impl Fn(usize) -> f64, best: &mut (f64, usize)) {
        match self.nodes[node] {
            Node::Leaf { start, end } => {
                for &i in &self.order[start..end] {
                    let d = miss(i as usize);
                    if d < best.0 || (d == best.0 && (i as usize) < best.1) {
                        *best = (d, i as usize);
                    }
                }
            }
            Node::Split { axis, split, below, above } => {
                let (near, far) = if query[axis] < split { (below, above) } else { (above, below) };
                self.search(near, query, miss, best);
                // The far side is no nearer than the plane; equal counts (a tie may still win
                // on its index), so only a strictly farther plane prunes.
                let gap = query[axis] - split;
                if gap * gap <= best.0 {
                    self.search(far, query, miss, best);
                }
            }
        }
    }
}

/// The coordinates of `points`, concatenated (the layout `SampleTree` indexes).
pub(crate) fn flat(points: impl IntoIterator<Item = Point3<f64>>) -> Vec<f64> {
    points.into_iter().flat_map(|p| [p.x, p.y, p.z]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The tree answers exactly what a scan does, ties (duplicated samples) included, for one
    /// and for two fingertips per sample.
    #[test]
    fn nearest_is_the_scan() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for tips in [1usize, 2] {
            // Points on a coarse lattice, so that many samples coincide and many are tied.
            let samples: Vec<Vec<Point3<f64>>> = (0..300)
                .map(|_| (0..tips).map(|_| Point3::from(nalgebra::Vector3::from_fn(|_, _| rng.random_range(0..5) as f64 * 0.01))).collect())
                .collect();
            let tree = SampleTree::new(3 * tips, samples.iter().map(|s| flat(s.iter().copied())));
            for _ in 0..500 {
                let targets: Vec<Point3<f64>> =
                    (0..tips).map(|_| Point3::from(nalgebra::Vector3::from_fn(|_, _| rng.random_range(-0.01..0.06)))).collect();
                let miss = |i: usize| samples[i].iter().zip(&targets).map(|(p, t)| (p - t).norm_squared()).sum::<f64>();
                let scan = (0..samples.len()).map(|i| (i, miss(i))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
                assert_eq!(tree.nearest(&flat(targets.iter().copied()), miss), Some(scan));
            }
        }
    }
}
