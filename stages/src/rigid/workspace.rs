//! Where each finger group can reach: random configurations of the group's variables (the
//! others at rest) and the fingertip centres they put in the palm frame. Label generation
//! picks from these the configurations that bring a fingertip near the object's surface,
//! then IK closes the remaining gap, so IK starts from a nearby, feasible seed.

use crate::hand::HandModel;
use crate::seed;
use nalgebra::{Point3, Vector3};
use rand::Rng;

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
}

impl Workspace {
    /// `samples` random configurations per finger group, drawn with `seed_value`.
    pub fn new(hand: &HandModel, samples: usize, seed_value: u64) -> Workspace {
        let groups = hand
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
        Workspace { groups }
    }
}
