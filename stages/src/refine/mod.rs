//! Refinement and validation of contact labels (paper section III-B): non-maximum suppression
//! on a heatmap ([`nms`]), seats for the hand on those contacts from its own reachable
//! fingertip configurations ([`seat`]), palm pose initialization by fitting the rest-pose
//! fingertips to the contacts under every assignment ([`init`], the fallback), the iterative
//! refinement ([`optimize`]) with its friction-cone force step ([`wrench`]), the physics check
//! in rapier ([`physics`]), and the whole recovery from a heatmap ([`recover`]).

pub mod init;
pub mod nms;
pub mod noise;
pub mod optimize;
pub mod physics;
pub mod recover;
pub mod seat;
pub mod wrench;
