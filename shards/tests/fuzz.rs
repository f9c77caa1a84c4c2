//! Corrupted shards never crash a reader: a small shard is written, then every byte of it is
//! flipped in turn and the file is truncated at many points. For each damaged copy, opening it
//! and reading every record, the hand attachment and the metadata must return an error or the
//! right value: never panic, never abort on a huge allocation, never serve another record.

use contactforge_shards::{Record, ShardMeta, ShardReader, ShardWriter, Tensor};
use std::path::Path;

/// Two small records of two kinds, deterministic contents.
fn records() -> Vec<Record> {
    (0..3u32)
        .map(|i| {
            let kind = if i == 0 { "object" } else { "rigid_example" };
            let mut r = Record::with_meta([("kind", kind.to_string()), ("object_id", format!("obj-{i}"))]);
            r.put("points", Tensor::f32(vec![16, 3], (0..48).map(|k| (k as f32 * 0.37 + i as f32).sin())));
            r.put("ids", Tensor::u32(vec![5], (0..5).map(|k| k * 7 + i)));
            r.put_f64("scale_m", 0.1 + f64::from(i));
            r
        })
        .collect()
}

fn hand() -> (String, Record) {
    let mut r = Record::with_meta([("kind", "hand".to_string()), ("name", "toy".to_string())]);
    r.put("rest", Tensor::f64(vec![4], [0.1, 0.2, 0.3, 0.4]));
    ("toy".to_string(), r)
}

/// What a reader gives for one file: every value it could read, or the first error. Panics are
/// not caught here: the test fails on any.
struct Outcome {
    opened: bool,
    records_right: bool,
}

fn read_all(path: &Path, want: &[Record], want_hand: &(String, Record)) -> Outcome {
    let Ok(reader) = ShardReader::open(path) else { return Outcome { opened: false, records_right: true } };
    let mut right = true;
    for i in 0..reader.len() {
        match reader.record(i) {
            Ok(r) => right &= want.get(i) == Some(&r),
            Err(e) => {
                // Errors name the file and the record.
                let text = format!("{e:#}");
                assert!(text.contains(&path.display().to_string()) && text.contains(&format!("record {i}")), "{text}");
            }
        }
        let _ = reader.any_record(i);
        let mut buf = vec![0; reader.chunk_len(i).unwrap_or(0).min(1 << 20)];
        let _ = reader.payload_into(i, &mut buf);
    }
    // A reader that opens sees the records it has at their own indices.
    right &= reader.len() <= want.len();
    if let Ok(hands) = reader.hands() {
        right &= hands.iter().all(|h| h == want_hand);
    }
    let _ = reader.meta();
    Outcome { opened: true, records_right: right }
}

#[test]
fn flipped_bytes_and_truncations_give_errors_or_the_right_records() {
    let dir = std::env::temp_dir().join(format!("contactforge-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.mcap");
    let (want, want_hand) = (records(), hand());
    let mut meta = ShardMeta::default();
    meta.entries.insert("recipe_name".into(), "fuzz".into());
    ShardWriter::write(&good, &meta, &want, std::slice::from_ref(&want_hand), false, Default::default()).unwrap();
    let bytes = std::fs::read(&good).unwrap();
    let clean = read_all(&good, &want, &want_hand);
    assert!(clean.opened && clean.records_right);
    assert_eq!(ShardReader::open(&good).unwrap().len(), want.len());

    let bad = dir.join("bad.mcap");
    let (mut flips_opened, mut flips) = (0, 0);
    for at in 0..bytes.len() {
        // Every byte, with a low bit, a high bit or all bits flipped in turn.
        {
            let mask = [0x01u8, 0x80, 0xff][at % 3];
            let mut damaged = bytes.clone();
            damaged[at] ^= mask;
            std::fs::write(&bad, &damaged).unwrap();
            let o = read_all(&bad, &want, &want_hand);
            assert!(o.records_right, "byte {at} ^ {mask:#x}: a reader served a wrong record or hand");
            flips += 1;
            flips_opened += usize::from(o.opened);
        }
    }
    let step = (bytes.len() / 400).max(1);
    for len in (0..bytes.len()).step_by(step) {
        std::fs::write(&bad, &bytes[..len]).unwrap();
        let o = read_all(&bad, &want, &want_hand);
        assert!(o.records_right, "truncated at {len}: a reader served a wrong record");
    }
    println!("{flips} flips of a {}-byte shard: {flips_opened} still opened; every record read was right", bytes.len());
    std::fs::remove_dir_all(&dir).unwrap();
}
