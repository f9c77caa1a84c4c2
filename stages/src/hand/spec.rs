//! Hand configuration (`manifests/hands/<name>.toml`): which URDF, which link is the palm, where
//! the fingertips touch, and how palm poses are drawn.

use crate::params::{require, ParamError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// A hand config (`manifests/hands/*.toml`): what the URDF does not say about grasping.
pub struct HandSpec {
    /// The hand's name in shards and reports.
    pub name: String,
    /// URDF file, relative to the config file's folder.
    pub urdf: String,
    /// Link whose frame is the hand frame (palm poses are poses of this frame).
    pub palm_link: String,
    /// Direction the palm faces, in the palm frame: it is turned to point into the object.
    pub approach: [f64; 3],
    /// The fingertips that make contacts.
    pub fingertips: Vec<Fingertip>,
    /// How palm poses are drawn: `approach` backs the palm off along a surface normal (hands
    /// with fingertips), `pad` puts a fingertip pad on the surface point (parallel grippers).
    #[serde(default)]
    pub(crate) palm_sampling: PalmSampling,
    /// Distance range (m) the palm backs off from the chosen surface point along its normal.
    pub backoff: [f64; 2],
    /// Joint values at rest, by joint name; joints not named rest mid-range.
    #[serde(default)]
    pub rest: BTreeMap<String, f64>,
    /// Extra couplings the URDF does not declare: `joint` follows `follows` like a URDF mimic.
    #[serde(default)]
    pub(crate) couplings: Vec<Coupling>,
    /// Points sampled over the collision geometry for penetration checks.
    #[serde(default = "default_collision_points")]
    pub(crate) collision_points: usize,
    /// Spheres per link (generated from the collision geometry) for self-collision checks.
    #[serde(default = "default_spheres_per_link")]
    pub(crate) spheres_per_link: usize,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum PalmSampling {
    #[default]
    Approach,
    Pad,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// One fingertip of a hand config.
pub struct Fingertip {
    /// The URDF link carrying it.
    pub link: String,
    /// Centre of the fingertip's contact sphere in the link frame.
    #[serde(default)]
    pub offset: [f64; 3],
    /// Radius of the contact sphere (0: a point contact at `offset`).
    #[serde(default)]
    pub radius: f64,
    /// For flat pads: the direction the pad pushes (link frame). A contact is only made where
    /// the surface's inward normal lies within `normal_cone_deg` of it.
    #[serde(default)]
    pub normal: Option<[f64; 3]>,
    #[serde(default = "default_normal_cone")]
    pub(crate) normal_cone_deg: f64,
}

fn default_normal_cone() -> f64 {
    40.0
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Coupling {
    pub joint: String,
    pub(crate) follows: String,
    #[serde(default = "one")]
    pub multiplier: f64,
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}
fn default_collision_points() -> usize {
    3000
}
fn default_spheres_per_link() -> usize {
    4
}

impl HandSpec {
    /// Value checks, each naming its key.
    pub fn check(&self) -> Result<(), ParamError> {
        require(!self.fingertips.is_empty(), "fingertips", || "a hand needs at least one fingertip".into())?;
        let n = self.approach.iter().map(|x| x * x).sum::<f64>().sqrt();
        require(n.is_finite() && n > 1e-9, "approach", || "must be a non-zero direction".into())?;
        let [lo, hi] = self.backoff;
        require(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi, "backoff", || format!("need 0 <= min <= max (got {lo}, {hi})"))?;
        let pads = self.palm_sampling != PalmSampling::Pad || self.fingertips.iter().all(|t| t.normal.is_some());
        require(pads, "palm_sampling", || "`pad` needs a `normal` on every fingertip".into())?;
        for (i, t) in self.fingertips.iter().enumerate() {
            let ok = t.radius.is_finite() && t.radius >= 0.0 && t.offset.iter().all(|x| x.is_finite());
            require(ok, &format!("fingertips[{i}]"), || "radius must be >= 0 and the offset finite".into())?;
        }
        Ok(())
    }
}
