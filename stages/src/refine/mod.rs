//! Refinement and validation of contact labels (paper section III-B): non-maximum suppression
//! on a heatmap ([`nms`]), palm pose initialization by fitting the rest-pose fingertips to the
//! contacts under every assignment ([`init`]), the friction-cone force step ([`wrench`]) and
//! the physics check in rapier ([`physics`]).

pub mod init;
pub mod nms;
pub mod optimize;
pub mod physics;
pub mod wrench;
