//! Rigid example records: one labelled grasp of one object at one scale by one hand. See
//! SCHEMA.md for every field.

use crate::fields::{Array, Codec, FieldSchema, List, Rows, Scalar, Text};
use crate::tensors::{Record, Tensor};

crate::record! {
    /// One labelled grasp of one object at one scale by one hand.
    pub struct RigidExampleRecord in "rigid_example" {
        object_id: String => Text,
        scale_index: u32 => Text,
        hand: String => Text,
        example_index: u32 => Text,
        seed: u64 => Text,
        palm_pose: [f64; 7] => Array,
        joint_pos: Vec<f64> => List,
        contact_ids: Vec<u32> => List,
        fingertip_ids: Vec<u32> => List,
        contact_points: Vec<[f64; 3]> => Rows,
        contact_normals: Vec<[f64; 3]> => Rows,
        fingertip_points: Vec<[f64; 3]> => Rows,
        forces: Vec<[f64; 3]> => Rows,
        friction: f64 => Scalar,
        wrench: [f64; 6] => Array,
        target_wrench: [f64; 6] => Array,
        dt: f64 => Scalar,
        translation: [f64; 3] => Array,
        rotation: [f64; 3] => Array,
        target_motion: Vec<[f32; 3]> => Rows,
        heatmap: Vec<f32> => List,
        force_map: Vec<[f32; 3]> => Rows,
        region_mask: Vec<u8> => List,
        hand_points: Vec<[f32; 3]> => Rows,
        penetration: f64 => Scalar,
        /// Articulated objects: P^J [6], the generalized force P^J . wrench, and the joint
        /// displacement over dt.
        joint: Option<([f64; 6], f64, f64)> => JointSpace,
        /// Force-closure certificate forces [K, 3], when the contacts are force closure.
        closure_forces: Option<Vec<[f64; 3]>> => Certificate,
    }
}

/// An articulated label's joint-space terms, as three tensors present together.
pub struct JointSpace;
impl Codec<Option<([f64; 6], f64, f64)>> for JointSpace {
    fn put(value: &Option<([f64; 6], f64, f64)>, r: &mut Record, _name: &str) {
        if let Some((projection, effort, displacement)) = value {
            Array::put(projection, r, "joint_projection");
            Scalar::put(effort, r, "joint_effort");
            Scalar::put(displacement, r, "joint_displacement");
        }
    }
    fn get(r: &Record, _name: &str) -> anyhow::Result<Option<([f64; 6], f64, f64)>> {
        if !r.tensors.contains_key("joint_projection") {
            return Ok(None);
        }
        Ok(Some((Array::get(r, "joint_projection")?, Scalar::get(r, "joint_effort")?, Scalar::get(r, "joint_displacement")?)))
    }
    fn schema(_name: &str) -> Vec<FieldSchema> {
        let optional = |f: FieldSchema| FieldSchema { optional: true, ..f };
        vec![
            optional(FieldSchema::tensor("joint_projection", "F64", 1)),
            optional(FieldSchema::tensor("joint_effort", "F64", 0)),
            optional(FieldSchema::tensor("joint_displacement", "F64", 0)),
        ]
    }
}

/// The force-closure flag and its certificate forces. Every label stores both, so that all
/// labels of a hand stack into one batch: without closure the forces are zeros, one row per
/// contact (`contact_ids` is written before this field).
pub struct Certificate;
impl Codec<Option<Vec<[f64; 3]>>> for Certificate {
    fn put(value: &Option<Vec<[f64; 3]>>, r: &mut Record, name: &str) {
        r.put("force_closure", Tensor::u8(vec![], [u8::from(value.is_some())]));
        let contacts = r.tensors.get("contact_ids").map_or(0, |t| t.shape[0]);
        Rows::put(value.as_ref().unwrap_or(&vec![[0.0; 3]; contacts]), r, name);
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<Option<Vec<[f64; 3]>>> {
        let closure: bool = crate::fields::Flag::get(r, "force_closure")?;
        closure.then(|| Rows::get(r, name)).transpose()
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::tensor("force_closure", "U8", 0), FieldSchema::tensor(name, "F64", 2)]
    }
}
