//! Hand records: one per hand of a run, stored as a shard attachment (`hands/<name>`), enough to
//! rebuild the hand without its config files. See SCHEMA.md for every field.

use crate::fields::{Codec, Csv, FieldSchema, List, Rows, Text};
use crate::tensors::{Record, Tensor};

crate::record! {
    /// A hand as the data needs it, and everything needed to re-check a label without the config
    /// files: the config's and the URDF's text and every mesh file the URDF names (so the hand
    /// rebuilds bit for bit), fingertips, the allowed-collision matrix and the rest-pose cloud
    /// (palm frame, normals out of the hand).
    pub struct HandRecord in "hand" {
        name: String => Text,
        urdf: String => Text,
        content_hash: String => Text,
        palm_link: String => Text,
        joint_names: Vec<String> => Csv,
        fingertip_links: Vec<String> => Csv,
        /// Link pairs never checked for self-collision, with the reason (`adjacent`, `at_rest`,
        /// `always`, `never`).
        allowed_collisions: Vec<(String, String, String)> => LinkPairs,
        config_text: String => Text,
        urdf_text: String => Text,
        lower: Vec<f64> => List,
        upper: Vec<f64> => List,
        rest: Vec<f64> => List,
        fingertip_radius: Vec<f64> => List,
        /// Contact sphere centres in their fingertip link's frame.
        fingertip_offsets: Vec<[f64; 3]> => Rows,
        /// Pad pushing directions (link frame); zero for round fingertips.
        pad_normals: Vec<[f64; 3]> => Rows,
        /// Mesh files by the filename the URDF writes, with their bytes.
        mesh_files: Vec<(String, Vec<u8>)> => MeshFiles,
        points: Vec<[f32; 3]> => Rows,
        normals: Vec<[f32; 3]> => Rows,
    }
}

/// The allowed-collision matrix in one metadata string: `;`-separated `link link reason`.
pub struct LinkPairs;
impl Codec<Vec<(String, String, String)>> for LinkPairs {
    fn put(value: &Vec<(String, String, String)>, r: &mut Record, name: &str) {
        let entries: Vec<String> = value.iter().map(|(a, b, why)| format!("{a} {b} {why}")).collect();
        r.meta.insert(name.into(), entries.join(";"));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<Vec<(String, String, String)>> {
        r.text(name)?
            .split(';')
            .filter(|s| !s.is_empty())
            .map(|entry| match entry.split(' ').collect::<Vec<_>>()[..] {
                [a, b, why] => Ok((a.to_string(), b.to_string(), why.to_string())),
                _ => anyhow::bail!("{name} entry {entry:?} is not `link link reason`"),
            })
            .collect()
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::meta(name)]
    }
}

/// Tensor-name prefix of the mesh files a hand record carries.
const MESH_FILE: &str = "mesh_file:";

/// Each mesh file as a U8 tensor `mesh_file:<filename>`.
pub struct MeshFiles;
impl Codec<Vec<(String, Vec<u8>)>> for MeshFiles {
    fn put(value: &Vec<(String, Vec<u8>)>, r: &mut Record, _name: &str) {
        for (file, bytes) in value {
            r.put(&format!("{MESH_FILE}{file}"), Tensor::u8(vec![bytes.len()], bytes.iter().copied()));
        }
    }
    fn get(r: &Record, _name: &str) -> anyhow::Result<Vec<(String, Vec<u8>)>> {
        r.tensors.iter().filter_map(|(name, t)| name.strip_prefix(MESH_FILE).map(|file| Ok((file.to_string(), t.as_u8()?)))).collect()
    }
    fn schema(_name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema { optional: true, ..FieldSchema::tensor(&format!("{MESH_FILE}<filename>"), "U8", 1) }]
    }
}
