//! Where each finger group can reach: random configurations of the group's variables (the
//! others at rest) and the fingertip centres they put in the palm frame. Label generation
//! picks from these the configurations that bring a fingertip near the object's surface,
//! then IK closes the remaining gap, so IK starts from a nearby, feasible seed.

use super::nearest::{flat, SampleTree};
use crate::hand::HandModel;
use crate::seed;
use nalgebra::{Point3, Vector3};
use rand::Rng;
use std::sync::OnceLock;

/// One reachable configuration of a finger group.
pub struct Sample {
    /// The group's variables' values.
    pub q: Vec<f64>,
    /// Centre of each of the group's tips (same order as `Group::tips`), palm frame.
    pub tips: Vec<Point3<f64>>,
    /// Pad direction of each tip that has one, palm frame.
    pub pads: Vec<Option<Vector3<f64>>>,
}

/// Sampled reachable configurations of every finger group, palm frame: where IK starts.
pub struct Workspace {
    /// Per finger group.
    pub groups: Vec<Vec<Sample>>,
    /// Per pair of slots (group, slot) in different groups, the distances between their
    /// fingertips over every pair of samples, sorted; built the first time one is asked for.
    distances: std::collections::BTreeMap<(Slot, Slot), OnceLock<Vec<Spacing>>>,
    /// Per finger group and subset of its tips (a bit mask), a k-d tree over those tips'
    /// centres in every sample; built the first time one is asked for.
    trees: std::collections::BTreeMap<(usize, u32), OnceLock<SampleTree>>,
}

/// Groups with more tips than this are scanned, not indexed (2^n subsets each).
const MAX_INDEXED_TIPS: usize = 8;

/// A fingertip of a finger group: (group, position in `Group::tips`).
pub type Slot = (usize, usize);

/// The distance between two fingertips, in samples `i` and `j` of their groups.
#[derive(Clone, Copy, Debug)]
pub struct Spacing {
    /// Distance between the fingertip centres (m).
    pub distance: f64,
    /// Sample of the first slot's group.
    pub i: u32,
    /// Sample of the second slot's group.
    pub j: u32,
}

impl Workspace {
    /// `samples` random configurations per finger group, drawn with `seed_value`.
    pub fn new(hand: &HandModel, samples: usize, seed_value: u64) -> Workspace {
        let groups: Vec<Vec<Sample>> = hand
            .groups
            .iter()
            .enumerate()
            .map(|(g, group)| {
                let mut rng = seed::rng(seed::derive(seed_value, &["workspace", &hand.name, &g.to_string()]));
                (0..samples)
                    .map(|_| {
                        let mut q = hand.rest.clone();
                        for &v in &group.vars {
                            let var = &hand.kin.variables[v];
                            q[v] = rng.random_range(var.lower..=var.upper);
                        }
                        let poses = hand.poses(&q);
                        let tips = group.tips.iter().map(|&t| hand.tip_position(&poses, t)).collect();
                        let pads = group
                            .tips
                            .iter()
                            .map(|&t| hand.tips[t].pad.map(|(n, _)| poses[hand.tips[t].link].rotation * n.into_inner()))
                            .collect();
                        Sample { q, tips, pads }
                    })
                    .collect()
            })
            .collect();
        let slots: Vec<Slot> = hand.groups.iter().enumerate().flat_map(|(g, group)| (0..group.tips.len()).map(move |t| (g, t))).collect();
        let distances =
            slots.iter().flat_map(|&a| slots.iter().filter(move |b| b.0 > a.0).map(move |&b| ((a, b), OnceLock::new()))).collect();
        let trees = hand
            .groups
            .iter()
            .enumerate()
            .filter(|(_, group)| group.tips.len() <= MAX_INDEXED_TIPS)
            .flat_map(|(g, group)| (1..1u32 << group.tips.len()).map(move |mask| ((g, mask), OnceLock::new())))
            .collect();
        Workspace { groups, distances, trees }
    }

    /// The sample of group `g` whose tips `slots[k]` lie nearest `targets[k]` (least sum of
    /// squared distances, summed in the order given), with that sum; ties go to the lowest
    /// index. Exactly what scanning every sample gives, usually from a few dozen of them.
    pub fn nearest(&self, g: usize, slots: &[usize], targets: &[Point3<f64>]) -> (usize, f64) {
        let samples = &self.groups[g];
        let miss = |i: usize| slots.iter().zip(targets).map(|(&s, t)| (samples[i].tips[s] - t).norm_squared()).sum::<f64>();
        let mask = slots.iter().fold(0u32, |m, &s| m | 1u32.checked_shl(s as u32).unwrap_or(0));
        let indexed = mask.count_ones() as usize == slots.len() && !slots.is_empty();
        if let Some(cell) = self.trees.get(&(g, mask)).filter(|_| indexed) {
            let mine: Vec<usize> = (0..u32::BITS as usize).filter(|&s| mask & (1 << s) != 0).collect();
            let tree = cell.get_or_init(|| SampleTree::new(3 * mine.len(), samples.iter().map(|x| flat(mine.iter().map(|&s| x.tips[s])))));
            // The query in the tree's coordinate order (its tips ascending).
            let query = flat(mine.iter().map(|s| targets[slots.iter().position(|x| x == s).unwrap()]));
            if let Some(found) = tree.nearest(&query, miss) {
                return found;
            }
        }
        (0..samples.len()).map(|i| (i, miss(i))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap_or((0, f64::INFINITY))
    }

    /// The `count` sample pairs of slots `a` and `b` (different groups, `a`'s first) whose
    /// fingertips are spaced nearest to `distance`, nearest first (ties by sample indices);
    /// `None` when the slots are not a pair of different groups in that order.
    pub fn spaced(&self, a: Slot, b: Slot, distance: f64, count: usize) -> Option<Vec<Spacing>> {
        let table = self.distances.get(&(a, b))?.get_or_init(|| {
            let (first, second) = (&self.groups[a.0], &self.groups[b.0]);
            let mut all: Vec<Spacing> = Vec::with_capacity(first.len() * second.len());
            for (i, s) in first.iter().enumerate() {
                for (j, t) in second.iter().enumerate() {
                    all.push(Spacing { distance: (s.tips[a.1] - t.tips[b.1]).norm(), i: i as u32, j: j as u32 });
                }
            }
            all.sort_by(|x, y| x.distance.total_cmp(&y.distance).then((x.i, x.j).cmp(&(y.i, y.j))));
            all
        });
        // Walk outwards from where `distance` would sort, taking the nearer side each time.
        let start = table.partition_point(|s| s.distance < distance);
        let (mut below, mut above) = (start, start);
        let mut out = Vec::with_capacity(count.min(table.len()));
        while out.len() < count && (below > 0 || above < table.len()) {
            let take_below = match (below.checked_sub(1).map(|k| &table[k]), table.get(above)) {
                (Some(l), Some(h)) => distance - l.distance <= h.distance - distance,
                (Some(_), None) => true,
                _ => false,
            };
            if take_below {
                below -= 1;
                out.push(table[below]);
            } else {
                out.push(table[above]);
                above += 1;
            }
        }
        Some(out)
    }
}
