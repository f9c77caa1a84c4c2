//! Writing and reading shard files.

use crate::tensors::Record;
use crate::{Kind, HAND_MEDIA_TYPE, MESSAGE_ENCODING, METADATA_NAME};
use anyhow::{bail, Context};
use mcap::records::{MessageHeader, MessageIndexEntry, Metadata};
use std::collections::BTreeMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Target uncompressed chunk size. Records are larger than this, so each record gets its own
/// chunk and random access decompresses only the record asked for.
const CHUNK_BYTES: u64 = 32 * 1024;

/// What every shard's metadata record says about the shard.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShardMeta {
    pub entries: BTreeMap<String, String>,
}

/// Field description stored as the schema record's data (informative; SCHEMA.md is normative).
const OBJECT_SCHEMA_TEXT: &str = include_str!("../SCHEMA.md");

pub struct ShardWriter;

impl ShardWriter {
    /// Write a complete shard atomically: into `<path>.tmp-<pid>`, fsync, then rename.
    /// A record's MCAP log time is its index in the shard: a shard never depends on how many
    /// records other shards hold, so shards of one run can be written on different machines.
    /// Records go to the channel of their `kind`; `hands` become attachments named `hands/<name>`.
    /// With `foxglove`, the examples are also drawn on Foxglove channels ([`crate::foxglove`]),
    /// after all records, so they never share a chunk with one.
    pub fn write(path: &Path, meta: &ShardMeta, records: &[Record], hands: &[(String, Record)], foxglove: bool) -> anyhow::Result<()> {
        let tmp = temp_path(path);
        let file = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut writer = mcap::WriteOptions::new()
            // LZ4, not zstd: random access decompresses one record per read, and LZ4 decodes
            // several times faster for about 10 % larger shards (bench_python_reader.py).
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(CHUNK_BYTES))
            .library(format!("contactforge {}", env!("CARGO_PKG_VERSION")))
            .profile("")
            .create(BufWriter::new(file))?;
        // Channels in a fixed order of first use, so equal records give equal bytes.
        let mut channels: Vec<(Kind, u16)> = Vec::new();
        for (i, record) in records.iter().enumerate() {
            let Some(kind) = Kind::of(record) else {
                bail!("record {i} has unknown kind {:?}", record.meta.get("kind"));
            };
            let channel = match channels.iter().find(|(k, _)| *k == kind) {
                Some(&(_, c)) => c,
                None => {
                    let schema = writer.add_schema(kind.schema(), "markdown", OBJECT_SCHEMA_TEXT.as_bytes())?;
                    let c = writer.add_channel(schema, kind.topic(), MESSAGE_ENCODING, &BTreeMap::new())?;
                    channels.push((kind, c));
                    c
                }
            };
            let t = i as u64;
            let header = MessageHeader { channel_id: channel, sequence: i as u32, log_time: t, publish_time: t };
            writer.write_to_known_channel(&header, &record.encode())?;
        }
        if foxglove {
            write_foxglove(&mut writer, records)?;
        }
        for (name, hand) in hands {
            writer.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: format!("hands/{name}"),
                media_type: HAND_MEDIA_TYPE.into(),
                data: std::borrow::Cow::Owned(hand.encode()),
            })?;
        }
        writer.write_metadata(&Metadata { name: METADATA_NAME.into(), metadata: meta.entries.clone() })?;
        writer.finish()?;
        let mut inner = writer.into_inner();
        inner.flush()?;
        inner.get_ref().sync_all()?;
        drop(inner);
        std::fs::rename(&tmp, path).with_context(|| format!("cannot move {} into place", tmp.display()))?;
        Ok(())
    }
}

fn write_foxglove<W: std::io::Write + std::io::Seek>(writer: &mut mcap::Writer<W>, records: &[Record]) -> anyhow::Result<()> {
    use crate::foxglove::{self as fg, CLOUD_TOPIC, FORCES_TOPIC, HAND_TOPIC, POINT_CLOUD_SCHEMA, SCENE_UPDATE_SCHEMA, TARGET_TOPIC};
    let mut channels: BTreeMap<&str, (u16, u32)> = BTreeMap::new(); // topic: (channel, next sequence)
    let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
    for (i, view) in fg::views(records)? {
        let t = i as u64 * 1_000_000_000;
        let extent = fg::extent(&view.cloud);
        let mut messages = vec![(CLOUD_TOPIC, POINT_CLOUD_SCHEMA, fg::point_cloud(t, &view.cloud, Some(("contact", &view.heat))))];
        messages.push((TARGET_TOPIC, POINT_CLOUD_SCHEMA, fg::point_cloud(t, &view.target, None)));
        if !view.hand.is_empty() {
            messages.push((HAND_TOPIC, POINT_CLOUD_SCHEMA, fg::point_cloud(t, &view.hand, None)));
        }
        messages.push((FORCES_TOPIC, SCENE_UPDATE_SCHEMA, fg::arrows(t, &view.arrows, extent)));
        for (topic, schema_name, data) in messages {
            let (channel, sequence) = match channels.get_mut(topic) {
                Some(c) => c,
                None => {
                    let schema = match schemas.get(schema_name) {
                        Some(&id) => id,
                        None => {
                            let id = writer.add_schema(schema_name, "jsonschema", fg::schema(schema_name).as_bytes())?;
                            schemas.insert(schema_name, id);
                            id
                        }
                    };
                    let c = writer.add_channel(schema, topic, "json", &BTreeMap::new())?;
                    channels.entry(topic).or_insert((c, 0))
                }
            };
            let header = MessageHeader { channel_id: *channel, sequence: *sequence, log_time: t, publish_time: t };
            writer.write_to_known_channel(&header, &data)?;
            *sequence += 1;
        }
    }
    Ok(())
}

/// The compressed bytes, compression and decompressed size of a chunk.
fn chunk_body<'a>(file: &'a [u8], index: &mcap::records::ChunkIndex) -> anyhow::Result<(std::borrow::Cow<'a, [u8]>, String, usize)> {
    let (start, end) = (index.chunk_start_offset as usize, (index.chunk_start_offset + index.chunk_length) as usize);
    let body = file.get(start + 9..end).context("chunk index points outside the file")?;
    let mcap::records::Record::Chunk { header, data } = mcap::parse_record(mcap::records::op::CHUNK, body)? else {
        bail!("chunk index does not point at a chunk");
    };
    Ok((data, header.compression, header.uncompressed_size as usize))
}

/// A chunk decompressed in one call into `out` (its decompressed size), then the byte range of
/// the payload of the message at `entry`. (mcap's `Summary::seek_message` streams the chunk
/// through its incremental reader, several times slower for the one-record chunks shards use.)
fn chunk_message_into(
    file: &[u8],
    index: &mcap::records::ChunkIndex,
    entry: &MessageIndexEntry,
    out: &mut [u8],
) -> anyhow::Result<std::ops::Range<usize>> {
    let (data, compression, size) = chunk_body(file, index)?;
    anyhow::ensure!(out.len() == size, "chunk buffer of {} bytes for a chunk of {size}", out.len());
    match compression.as_str() {
        "" => {
            anyhow::ensure!(data.len() == size, "uncompressed chunk of {} bytes, its header says {size}", data.len());
            out.copy_from_slice(&data);
        }
        "zstd" => {
            let n = zstd::bulk::decompress_to_buffer(&data, out)?;
            anyhow::ensure!(n == size, "chunk decompressed to {n} bytes, its header says {size}");
        }
        "lz4" => crate::lz4_frame::decompress_into(&data, out)?,
        other => bail!("unsupported chunk compression {other:?}"),
    }
    // A message record: opcode (1), length (8), channel id (2), sequence (4), log and publish
    // times (8 + 8), then the payload.
    let chunk = &*out;
    let at = entry.offset as usize;
    let head = chunk.get(at..at + 9).context("message offset outside its chunk")?;
    anyhow::ensure!(head[0] == mcap::records::op::MESSAGE, "message index points at opcode {:#x}", head[0]);
    let len = u64::from_le_bytes(head[1..9].try_into().unwrap()) as usize;
    let record = chunk.get(at + 9..at + 9 + len).context("message runs past its chunk")?;
    anyhow::ensure!(len >= 22, "message record of {len} bytes is too short");
    anyhow::ensure!(u64::from_le_bytes(record[6..14].try_into().unwrap()) == entry.log_time, "message log time disagrees with its index");
    Ok(at + 9 + 22..at + 9 + len)
}

fn chunk_message(
    file: &[u8],
    index: &mcap::records::ChunkIndex,
    entry: &MessageIndexEntry,
) -> anyhow::Result<(Vec<u8>, std::ops::Range<usize>)> {
    let mut out = vec![0; index.uncompressed_size as usize];
    let range = chunk_message_into(file, index, entry, &mut out)?;
    Ok((out, range))
}

fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}", std::process::id()));
    path.with_file_name(name)
}

/// Random access to the records of one shard. The file is memory-mapped, so opening many
/// shards costs address space, not memory; shards are only ever replaced by rename, never
/// rewritten in place, which is what makes the mapping safe to hold.
pub struct ShardReader {
    bytes: memmap2::Mmap,
    summary: mcap::Summary,
    /// (chunk index position, message index entry, record kind), in record order.
    index: Vec<(usize, MessageIndexEntry, Kind)>,
}

impl ShardReader {
    pub fn open(path: &Path) -> anyhow::Result<ShardReader> {
        let file = std::fs::File::open(path).with_context(|| format!("cannot read shard {}", path.display()))?;
        // SAFETY: see the type's comment; a shard file is never modified after its rename.
        let bytes = unsafe { memmap2::Mmap::map(&file) }.with_context(|| format!("cannot map shard {}", path.display()))?;
        let summary = mcap::Summary::read(&bytes)
            .with_context(|| format!("{} is not a readable MCAP file", path.display()))?
            .with_context(|| format!("{} has no summary section (was it finished?)", path.display()))?;
        let mut index = Vec::new();
        for (ci, chunk) in summary.chunk_indexes.iter().enumerate() {
            for (channel, entries) in summary.read_message_indexes(&bytes, chunk)? {
                if let Some(kind) = Kind::from_topic(&channel.topic) {
                    index.extend(entries.into_iter().map(|e| (ci, e, kind)));
                }
            }
        }
        index.sort_by_key(|(_, e, _)| e.log_time);
        Ok(ShardReader { bytes, summary, index })
    }

    pub fn len(&self) -> usize {
        self.index.len()
    }
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The raw payload of record `i` (in shard order).
    pub fn payload(&self, i: usize) -> anyhow::Result<Vec<u8>> {
        let Some((ci, entry, _)) = self.index.get(i) else {
            bail!("record {i} out of range: the shard has {} records", self.len());
        };
        let (mut chunk, range) =
            chunk_message(&self.bytes, &self.summary.chunk_indexes[*ci], entry).with_context(|| format!("record {i}"))?;
        chunk.truncate(range.end);
        Ok(chunk.split_off(range.start))
    }

    /// Decompressed size of the chunk holding record `i`: the buffer [`payload_into`](Self::payload_into) needs.
    pub fn chunk_len(&self, i: usize) -> anyhow::Result<usize> {
        let Some((ci, _, _)) = self.index.get(i) else {
            bail!("record {i} out of range: the shard has {} records", self.len());
        };
        Ok(self.summary.chunk_indexes[*ci].uncompressed_size as usize)
    }

    /// Decompress the chunk of record `i` into `out` (of [`chunk_len`](Self::chunk_len) bytes)
    /// and return where the record's payload sits in it: readers that own a buffer (a Python
    /// `bytes` object) get the record with no copy at all.
    pub fn payload_into(&self, i: usize, out: &mut [u8]) -> anyhow::Result<std::ops::Range<usize>> {
        let Some((ci, entry, _)) = self.index.get(i) else {
            bail!("record {i} out of range: the shard has {} records", self.len());
        };
        chunk_message_into(&self.bytes, &self.summary.chunk_indexes[*ci], entry, out).with_context(|| format!("record {i}"))
    }

    pub fn record(&self, i: usize) -> anyhow::Result<Record> {
        Record::decode(&self.payload(i)?).with_context(|| format!("record {i}"))
    }

    /// MCAP log time of record `i`: its index in the shard, as written.
    pub fn log_time(&self, i: usize) -> Option<u64> {
        self.index.get(i).map(|(_, e, _)| e.log_time)
    }

    /// Kind of record `i`, from its channel, without
    /// decoding it.
    pub fn kind(&self, i: usize) -> Option<Kind> {
        self.index.get(i).map(|(_, _, k)| *k)
    }

    /// Record `i` decoded into the type of its kind.
    pub fn any_record(&self, i: usize) -> anyhow::Result<crate::AnyRecord> {
        crate::AnyRecord::decode(&self.record(i)?).with_context(|| format!("record {i}"))
    }

    /// The hand records attached to the shard, by name.
    pub fn hands(&self) -> anyhow::Result<Vec<(String, Record)>> {
        let mut out = Vec::new();
        for idx in &self.summary.attachment_indexes {
            if let Some(name) = idx.name.strip_prefix("hands/") {
                let a = mcap::read::attachment(&self.bytes, idx)?;
                out.push((name.to_string(), Record::decode(&a.data).with_context(|| format!("hand attachment {name}"))?));
            }
        }
        Ok(out)
    }

    pub fn meta(&self) -> anyhow::Result<ShardMeta> {
        for idx in &self.summary.metadata_indexes {
            if idx.name == METADATA_NAME {
                let m = mcap::read::metadata(&self.bytes, idx)?;
                return Ok(ShardMeta { entries: m.metadata });
            }
        }
        bail!("shard has no {METADATA_NAME} metadata record")
    }
}
