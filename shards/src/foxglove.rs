//! Optional Foxglove channels (recipe `foxglove = true`), so a person can open a shard in
//! Foxglove or Lichtblick and step through its examples in a 3D panel. They are JSON messages
//! with Foxglove's own schema names, which those viewers render without any plugin:
//!
//! - `/foxglove/cloud` (`foxglove.PointCloud`): the example's cloud with a `contact` field (the
//!   heatmap), to colour by;
//! - `/foxglove/target` (`foxglove.PointCloud`): the cloud after the target motion;
//! - `/foxglove/hand` (`foxglove.PointCloud`): a rigid example's hand points;
//! - `/foxglove/forces` (`foxglove.SceneUpdate`): one arrow per contact force (rigid), push
//!   (deformable) or grasp motion (cloth), starting at its point.
//!
//! Example `i` of a shard is shown at `i` seconds (its record's log time is `i`, in ns). The
//! record channels stay the data of record; these are derived from them at write time.

use crate::{AnyRecord, ObjectRecord, Record};
use serde_json::{json, Value};

pub const CLOUD_TOPIC: &str = "/foxglove/cloud";
pub const TARGET_TOPIC: &str = "/foxglove/target";
pub const HAND_TOPIC: &str = "/foxglove/hand";
pub const FORCES_TOPIC: &str = "/foxglove/forces";
pub const POINT_CLOUD_SCHEMA: &str = "foxglove.PointCloud";
pub const SCENE_UPDATE_SCHEMA: &str = "foxglove.SceneUpdate";
pub const FRAME: &str = "world";
/// Foxglove's `NumericType` for 32-bit floats.
const FLOAT32: u32 = 7;

/// A shard example as Foxglove draws it.
pub struct View {
    pub cloud: Vec<[f32; 3]>,
    pub heat: Vec<f32>,
    pub target: Vec<[f32; 3]>,
    pub hand: Vec<[f32; 3]>,
    /// (start, vector) per arrow, in the cloud's units.
    pub arrows: Vec<([f64; 3], [f64; 3])>,
}

/// The view of every example among `records` (a whole shard, in order), with its record
/// index. A rigid example's cloud is in the object record before it.
pub fn views(records: &[Record]) -> anyhow::Result<Vec<(usize, View)>> {
    let mut out = Vec::new();
    let mut object: Option<ObjectRecord> = None;
    for (i, r) in records.iter().enumerate() {
        let view = match AnyRecord::decode(r)? {
            AnyRecord::Object(o) => {
                object = Some(o);
                continue;
            }
            AnyRecord::RigidExample(e) => {
                let o = object.as_ref().filter(|o| o.object_id == e.object_id && o.scale_index == e.scale_index);
                let o = o.ok_or_else(|| anyhow::anyhow!("record {i}: rigid example without its object record before it"))?;
                View {
                    target: o.points.iter().zip(&e.target_motion).map(|(p, m)| std::array::from_fn(|a| p[a] + m[a])).collect(),
                    cloud: o.points.clone(),
                    heat: e.heatmap,
                    hand: e.hand_points,
                    arrows: e.contact_points.iter().copied().zip(e.forces.iter().copied()).collect(),
                }
            }
            AnyRecord::MpmExample(e) => {
                let hot: Vec<usize> = (0..e.points.len()).filter(|&k| e.heatmap[k] > 0.0).collect();
                let centre: [f64; 3] =
                    std::array::from_fn(|a| hot.iter().map(|&k| e.points[k][a] as f64).sum::<f64>() / hot.len().max(1) as f64);
                View { arrows: vec![(centre, e.force)], cloud: e.points, heat: e.heatmap, target: e.target_points, hand: Vec::new() }
            }
            AnyRecord::ClothExample(e) => {
                let arrows = e
                    .grasp_points
                    .iter()
                    .zip(&e.grasp_motion)
                    .map(|(&g, m)| (e.points[g as usize].map(f64::from), m.map(f64::from)))
                    .collect();
                View { arrows, cloud: e.points, heat: e.heatmap, target: e.target_points, hand: Vec::new() }
            }
        };
        out.push((i, view));
    }
    Ok(out)
}

fn stamp(t_ns: u64) -> Value {
    json!({"sec": t_ns / 1_000_000_000, "nsec": t_ns % 1_000_000_000})
}

fn identity_pose() -> Value {
    json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
}

/// A `foxglove.PointCloud` of float32 x, y, z and, if given, one more float32 field per point.
pub fn point_cloud(t_ns: u64, points: &[[f32; 3]], field: Option<(&str, &[f32])>) -> Vec<u8> {
    let stride = if field.is_some() { 16 } else { 12 };
    let mut data = Vec::with_capacity(points.len() * stride);
    for (k, p) in points.iter().enumerate() {
        for c in p {
            data.extend_from_slice(&c.to_le_bytes());
        }
        if let Some((_, values)) = field {
            data.extend_from_slice(&values[k].to_le_bytes());
        }
    }
    let mut fields = vec![
        json!({"name": "x", "offset": 0, "type": FLOAT32}),
        json!({"name": "y", "offset": 4, "type": FLOAT32}),
        json!({"name": "z", "offset": 8, "type": FLOAT32}),
    ];
    if let Some((name, _)) = field {
        fields.push(json!({"name": name, "offset": 12, "type": FLOAT32}));
    }
    let msg = json!({"timestamp": stamp(t_ns), "frame_id": FRAME, "pose": identity_pose(), "point_stride": stride, "fields": fields, "data": base64(&data)});
    serde_json::to_vec(&msg).expect("JSON values serialize")
}

/// The rotation taking +x (a Foxglove arrow's direction) onto `d`, as a unit quaternion.
pub fn arrow_orientation(d: [f64; 3]) -> [f64; 4] {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if n < 1e-300 {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let u = d.map(|c| c / n);
    if u[0] < -1.0 + 1e-12 {
        return [0.0, 0.0, 1.0, 0.0]; // half a turn about z
    }
    // Half-way quaternion: axis x × u, w = 1 + x·u, normalized.
    let q = [0.0, -u[2], u[1], 1.0 + u[0]];
    let m = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    q.map(|c| c / m)
}

/// A `foxglove.SceneUpdate` with one entity, `forces`, holding the arrows; `extent` (the size
/// of the cloud) sets their thickness and the length of the largest.
pub fn arrows(t_ns: u64, arrows: &[([f64; 3], [f64; 3])], extent: f64) -> Vec<u8> {
    let biggest = arrows.iter().map(|(_, v)| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).fold(0.0, f64::max).max(1e-12);
    let scale = 0.3 * extent / biggest;
    let list: Vec<Value> = arrows
        .iter()
        .map(|(p, v)| {
            let q = arrow_orientation(*v);
            let length = scale * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            json!({
                "pose": {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}},
                "shaft_length": 0.8 * length, "shaft_diameter": 0.01 * extent, "head_length": 0.2 * length, "head_diameter": 0.025 * extent,
                "color": {"r": 0.1, "g": 0.2, "b": 0.9, "a": 1.0}
            })
        })
        .collect();
    let entity = json!({
        "timestamp": stamp(t_ns), "frame_id": FRAME, "id": "forces", "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
        "metadata": [], "arrows": list, "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": []
    });
    serde_json::to_vec(&json!({"deletions": [], "entities": [entity]})).expect("JSON values serialize")
}

/// Largest side of the points' bounding box.
pub fn extent(points: &[[f32; 3]]) -> f64 {
    let mut lo = [f32::MAX; 3];
    let mut hi = [f32::MIN; 3];
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (0..3).map(|a| (hi[a] - lo[a]) as f64).fold(0.0, f64::max)
}

fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// JSON Schemas of the two Foxglove message types, as far as these messages use them.
pub fn schema(name: &str) -> &'static str {
    match name {
        POINT_CLOUD_SCHEMA => POINT_CLOUD_JSON_SCHEMA,
        _ => SCENE_UPDATE_JSON_SCHEMA,
    }
}

const POINT_CLOUD_JSON_SCHEMA: &str = r#"{"title":"foxglove.PointCloud","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}},"point_stride":{"type":"integer"},"fields":{"type":"array","items":{"type":"object","properties":{"name":{"type":"string"},"offset":{"type":"integer"},"type":{"type":"integer"}}}},"data":{"type":"string","contentEncoding":"base64"}}}"#;

const SCENE_UPDATE_JSON_SCHEMA: &str = r#"{"title":"foxglove.SceneUpdate","type":"object","properties":{"deletions":{"type":"array","items":{"type":"object"}},"entities":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_locked":{"type":"boolean"},"metadata":{"type":"array"},"arrows":{"type":"array","items":{"type":"object","properties":{"pose":{"type":"object"},"shaft_length":{"type":"number"},"shaft_diameter":{"type":"number"},"head_length":{"type":"number"},"head_diameter":{"type":"number"},"color":{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}}}},"cubes":{"type":"array"},"spheres":{"type":"array"},"cylinders":{"type":"array"},"lines":{"type":"array"},"triangles":{"type":"array"},"texts":{"type":"array"},"models":{"type":"array"}}}}}}"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_examples() {
        for (plain, coded) in
            [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foob", "Zm9vYg=="), ("fooba", "Zm9vYmE="), ("foobar", "Zm9vYmFy")]
        {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
    }

    #[test]
    fn arrows_point_along_their_vector() {
        for d in [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.3, -0.4, 1.2], [-0.9, 0.1, -0.2]] {
            let [x, y, z, w] = arrow_orientation(d);
            // Rotate +x by q: the first column of the rotation matrix.
            let r = [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 2.0 * (x * z - w * y)];
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            for a in 0..3 {
                assert!((r[a] - d[a] / n).abs() < 1e-12, "{d:?} -> {r:?}");
            }
        }
        for s in [POINT_CLOUD_JSON_SCHEMA, SCENE_UPDATE_JSON_SCHEMA] {
            serde_json::from_str::<Value>(s).unwrap();
        }
    }
}
