//! Contact heatmaps as ManiFM builds them: a Gaussian of the geodesic distance (shortest path
//! over the cloud's k-nearest-neighbour graph) around each contact, sigma = extent / 25.

use nalgebra::Vector3;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

#[derive(PartialEq)]
struct Entry(f64, u32);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    // Reversed: BinaryHeap pops the smallest distance first; ties by index for determinism.
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}

/// Geodesic distances from `source` to every point (infinite where the graph is disconnected).
pub(crate) fn geodesic(graph: &[Vec<(u32, f64)>], source: usize) -> Vec<f64> {
    let mut dist = vec![f64::INFINITY; graph.len()];
    let mut heap = BinaryHeap::new();
    dist[source] = 0.0;
    heap.push(Entry(0.0, source as u32));
    while let Some(Entry(d, i)) = heap.pop() {
        if d > dist[i as usize] {
            continue;
        }
        for &(j, w) in &graph[i as usize] {
            let nd = d + w;
            if nd < dist[j as usize] {
                dist[j as usize] = nd;
                heap.push(Entry(nd, j));
            }
        }
    }
    dist
}

/// Per-contact Gaussian weights exp(-g^2 / 2 sigma^2), one row per contact.
pub(crate) fn contact_weights(graph: &[Vec<(u32, f64)>], contacts: &[usize], sigma: f64) -> Vec<Vec<f32>> {
    contacts.iter().map(|&c| geodesic(graph, c).iter().map(|g| (-(g * g) / (2.0 * sigma * sigma)).exp() as f32).collect()).collect()
}

/// Heatmap: the strongest contact weight at each point (1 at the contacts).
pub fn heatmap(weights: &[Vec<f32>], n: usize) -> Vec<f32> {
    (0..n).map(|i| weights.iter().map(|w| w[i]).fold(0.0, f32::max)).collect()
}

/// Force map: each contact's force spread with its Gaussian weight, summed over contacts.
pub fn force_map(weights: &[Vec<f32>], forces: &[Vector3<f64>], n: usize) -> Vec<[f32; 3]> {
    (0..n)
        .map(|i| {
            let f: Vector3<f64> = weights.iter().zip(forces).map(|(w, f)| f * w[i] as f64).sum();
            [f.x as f32, f.y as f32, f.z as f32]
        })
        .collect()
}
