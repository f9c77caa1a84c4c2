//! SCHEMA.md is the format's contract for readers that never see this code. These tests read
//! it as text and compare every record kind's entries (metadata keys, tensor names, dtypes and
//! ranks) with what the record declarations store, so neither can change without the other.

use contactforge_shards::fields::{FieldSchema, Fields, Storage};
use contactforge_shards::{ClothExampleRecord, HandRecord, Kind, MpmExampleRecord, ObjectRecord, Record, RigidExampleRecord};
use std::collections::{BTreeMap, BTreeSet};

const SCHEMA: &str = include_str!("../SCHEMA.md");
const DTYPES: [&str; 5] = ["F64", "F32", "U32", "U16", "U8"];

/// What one section of SCHEMA.md documents: metadata keys and tensors (dtype, rank).
#[derive(Debug, Default)]
struct Documented {
    meta: BTreeSet<String>,
    tensors: BTreeMap<String, (String, usize)>,
}

/// The `### ` section whose title names `needle`, up to the next heading.
fn section(needle: &str) -> String {
    let mut out = String::new();
    let mut inside = false;
    for line in SCHEMA.lines() {
        if line.starts_with("#") {
            inside = line.starts_with("### ") && line.contains(needle);
            continue;
        }
        if inside {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(!out.is_empty(), "SCHEMA.md has no section titled with {needle:?}");
    out
}

fn backticked(text: &str) -> Vec<String> {
    text.split('`').skip(1).step_by(2).map(str::to_string).collect()
}

/// Rank of a documented shape such as `[]`, `[N]`, `[K, 3]`, `[P + 1]`.
fn rank(shape: &str) -> usize {
    let inner = shape.trim().trim_start_matches('[').trim_end_matches(']').trim();
    if inner.is_empty() {
        0
    } else {
        inner.split(',').count()
    }
}

fn shapes(text: &str) -> Vec<String> {
    text.split('[').skip(1).map(|s| format!("[{}", &s[..=s.find(']').expect("closed shape")])).collect()
}

/// Tensors from table rows: `| names | dtypes | shapes | meaning |`, where a row may list
/// several names with one dtype and shape, or one each.
fn table_tensors(text: &str, doc: &mut Documented) {
    for line in text.lines().filter(|l| l.starts_with("| `")) {
        let cols: Vec<&str> = line.split('|').collect();
        let names = backticked(cols[1]);
        let dtypes: Vec<&str> = cols[2].split(',').map(str::trim).collect();
        let shapes = shapes(cols[3]);
        for (i, name) in names.iter().enumerate() {
            let dtype = dtypes[i.min(dtypes.len() - 1)];
            let shape = &shapes[i.min(shapes.len() - 1)];
            assert!(DTYPES.contains(&dtype), "SCHEMA.md row {line:?}: unknown dtype {dtype}");
            doc.tensors.insert(name.clone(), (dtype.to_string(), rank(shape)));
        }
    }
}

/// Tensors from prose: one or more backticked names (joined by `,` / `and`) followed by
/// `(DTYPE [shape]`.
fn prose_tensors(text: &str, doc: &mut Documented) {
    let mut rest = text;
    while let Some(at) = rest.find("` (") {
        let after = &rest[at + 3..];
        let dtype = DTYPES.into_iter().find(|d| after.starts_with(&format!("{d} [")));
        if let Some(dtype) = dtype {
            let shape = &after[dtype.len() + 1..=after.find(']').unwrap()];
            // Walk back over the names that share this dtype.
            let mut names = Vec::new();
            let mut head = &rest[..at];
            while let Some(open) = head.rfind('`') {
                names.push(head[open + 1..].to_string());
                head = &head[..open];
                let joined = [", and ", ", ", " and "].into_iter().find(|sep| head.ends_with(&format!("`{sep}")));
                match joined {
                    Some(sep) => head = &head[..head.len() - sep.len() - 1],
                    None => break,
                }
            }
            for name in names {
                doc.tensors.insert(name, (dtype.to_string(), rank(shape)));
            }
        }
        rest = &rest[at + 3..];
    }
}

/// Metadata keys: in each paragraph that introduces metadata, the backticked words outside
/// parentheses that are not values (`kind` = `object`), up to where tensors begin.
fn metadata(prose: &str, doc: &mut Documented) {
    for paragraph in prose.split("\n\n") {
        let paragraph = paragraph.replace('\n', " ");
        let Some(at) = paragraph.find("etadata") else { continue };
        let mut text = &paragraph[at..];
        if let Some(end) = text.find(" and tensors") {
            text = &text[..end];
        }
        let (mut depth, mut in_tick, mut word, mut before) = (0i32, false, String::new(), String::new());
        for c in text.chars() {
            match c {
                '`' if in_tick => {
                    in_tick = false;
                    if depth == 0 && !before.trim_end().ends_with('=') {
                        doc.meta.insert(std::mem::take(&mut word));
                    }
                    word.clear();
                    before.clear();
                }
                '`' => in_tick = true,
                _ if in_tick => word.push(c),
                '(' => depth += 1,
                ')' => depth -= 1,
                _ => before.push(c),
            }
        }
    }
}

fn documented(needle: &str) -> Documented {
    let text = section(needle);
    let mut doc = Documented::default();
    table_tensors(&text, &mut doc);
    let prose: String = text.lines().filter(|l| !l.starts_with('|')).collect::<Vec<_>>().join("\n");
    prose_tensors(&prose.replace('\n', " "), &mut doc);
    metadata(&prose, &mut doc);
    doc
}

fn compare(what: &str, needle: &str, fields: Vec<FieldSchema>) {
    let doc = documented(needle);
    let mut meta = BTreeSet::new();
    let mut tensors = BTreeMap::new();
    for f in fields {
        match f.storage {
            Storage::Meta => {
                meta.insert(f.name);
            }
            Storage::Tensor { dtype, rank } => {
                tensors.insert(f.name, (dtype.to_string(), rank));
            }
        }
    }
    assert_eq!(meta, doc.meta, "{what}: metadata keys in the code (left) and in SCHEMA.md (right) differ");
    assert_eq!(tensors, doc.tensors, "{what}: tensors (dtype, rank) in the code (left) and in SCHEMA.md (right) differ");
}

#[test]
fn schema_md_documents_exactly_what_every_record_kind_stores() {
    for kind in Kind::ALL {
        // Sections are titled by schema name, or by topic.
        let needle = if section_exists(kind.schema()) { kind.schema() } else { kind.topic() };
        compare(kind.name(), needle, kind.fields());
    }
    compare("hand", "Hand attachments", HandRecord::fields_schema());
}

fn section_exists(needle: &str) -> bool {
    SCHEMA.lines().any(|l| l.starts_with("### ") && l.contains(needle))
}

#[test]
fn the_schema_reader_sees_a_disagreement() {
    // The comparison above is only as good as its reading of SCHEMA.md: a section with a
    // wrong dtype, a missing tensor or an extra metadata key must read differently.
    let doc = documented("contactforge.MpmExample.v1");
    assert_eq!(doc.tensors["particles"], ("U32".to_string(), 0));
    assert_eq!(doc.tensors["particle_volume"], ("F64".to_string(), 0));
    assert_eq!(doc.tensors["body_offset"], ("F64".to_string(), 1));
    assert!(doc.meta.contains("settle_steps") && !doc.meta.contains("mpm_example"));
    let hand = documented("Hand attachments");
    assert_eq!(hand.tensors["lower"], ("F64".to_string(), 1));
    assert_eq!(hand.tensors["normals"], ("F32".to_string(), 2));
    assert!(hand.meta.contains("fingertip_links") && !hand.meta.contains("hands/<name>"));
    let rigid = documented("contactforge.RigidExample.v1");
    assert_eq!(rigid.tensors["joint_displacement"], ("F64".to_string(), 0));
}

/// Every stored entry is declared, with its dtype and rank, and a record reads back equal.
fn round_trip<T: Fields + PartialEq + std::fmt::Debug>(value: T, what: &str) {
    let mut r = Record::default();
    value.put_fields(&mut r);
    let declared = T::fields_schema();
    let find = |name: &str| declared.iter().find(|f| f.name == name).unwrap_or_else(|| panic!("{what}: {name} is not declared"));
    for key in r.meta.keys() {
        assert_eq!(find(key).storage, Storage::Meta, "{what}: {key}");
    }
    for (name, t) in &r.tensors {
        let name = if name.starts_with("mesh_file:") { "mesh_file:<filename>" } else { name };
        assert_eq!(find(name).storage, Storage::Tensor { dtype: t.dtype, rank: t.shape.len() }, "{what}: {name}");
    }
    for f in declared.iter().filter(|f| !f.optional) {
        assert!(r.meta.contains_key(&f.name) || r.tensors.contains_key(&f.name), "{what}: {} is declared but not written", f.name);
    }
    assert_eq!(T::get_fields(&Record::decode(&r.encode()).unwrap()).unwrap(), value, "{what}");
}

#[test]
fn records_write_what_they_declare_and_read_back_equal() {
    let object = ObjectRecord {
        object_id: "box-000".into(),
        points: vec![[0.1, 0.2, 0.3]; 4],
        mesh_faces: vec![[0, 1, 2]],
        articulation: Some(Default::default()),
        ..Default::default()
    };
    round_trip(object, "object");
    let rigid = RigidExampleRecord {
        contact_ids: vec![3, 4],
        forces: vec![[0.1, 0.0, 1.0]; 2],
        joint: Some(([1.0; 6], 0.5, 0.01)),
        closure_forces: Some(vec![[0.2, 0.0, 0.5]; 2]),
        ..Default::default()
    };
    round_trip(rigid.clone(), "rigid example");
    round_trip(RigidExampleRecord { closure_forces: None, joint: None, ..rigid }, "rigid example without closure");
    round_trip(MpmExampleRecord { points: vec![[0.5; 3]; 3], target_points: vec![[0.6; 3]; 3], ..Default::default() }, "mpm");
    round_trip(ClothExampleRecord { motion: "fold".into(), grasp_points: vec![7], ..Default::default() }, "cloth");
    let hand = HandRecord {
        joint_names: vec!["a".into(), "b".into()],
        allowed_collisions: vec![("palm".into(), "f1".into(), "adjacent".into())],
        mesh_files: vec![("palm.stl".into(), vec![1, 2, 3])],
        ..Default::default()
    };
    round_trip(hand, "hand");
}
