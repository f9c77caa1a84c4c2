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

/// How record chunks are stored.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChunkCompression {
    /// LZ4 frames: about three quarters of the raw bytes, decoded at several GB/s.
    #[default]
    Lz4,
    /// Raw bytes: about a third larger than LZ4, and a random read skips the decoding (the
    /// layout for training-time reads, `scripts/bench.sh python`).
    None,
}

pub struct ShardWriter;

impl ShardWriter {
    /// Write a complete shard atomically: into `<path>.tmp-<pid>`, fsync, then rename.
    /// A record's MCAP log time is its index in the shard: a shard never depends on how many
    /// records other shards hold, so shards of one run can be written on different machines.
    /// Records go to the channel of their `kind`; `hands` become attachments named `hands/<name>`.
    /// With `foxglove`, the examples are also drawn on Foxglove channels ([`crate::foxglove`]),
    /// after all records, so they never share a chunk with one. Chunks are stored as
    /// `compression` says.
    pub fn write(
        path: &Path,
        meta: &ShardMeta,
        records: &[Record],
        hands: &[(String, Record)],
        foxglove: bool,
        compression: ChunkCompression,
    ) -> anyhow::Result<()> {
        let tmp = temp_path(path);
        let file = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut writer = mcap::WriteOptions::new()
            // LZ4, not zstd: random access decompresses one record per read, and LZ4 decodes
            // several times faster for about 10 % larger shards (bench_python_reader.py).
            .compression(match compression {
                ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
                ChunkCompression::None => None,
            })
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

/// Largest decompressed chunk a reader allocates for (shards write 32 KiB chunks, one record
/// each): a corrupted size field is refused instead of becoming an allocation that aborts.
const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Runs `read` on untrusted bytes, turning a panic inside it (the mcap parser meeting a
/// corrupted length) into an error.
fn guarded<T>(what: &str, read: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)).unwrap_or_else(|_| bail!("{what}: malformed data"))
}

/// The summary section's CRC (the footer's `summary_crc`, when the writer set one) against the
/// bytes it covers: the summary and summary offset sections and the footer up to the CRC.
fn check_summary_crc(file: &[u8]) -> anyhow::Result<()> {
    // The file ends with the footer record (opcode, length, summary start, summary offset
    // start, CRC: 1 + 8 + 8 + 8 + 4 bytes) and the 8-byte magic.
    let footer_at = file.len().checked_sub(8 + 29).context("file too short for an MCAP footer")?;
    let footer = &file[footer_at..file.len() - 8];
    anyhow::ensure!(footer[0] == mcap::records::op::FOOTER, "no MCAP footer at the end (truncated?)");
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().unwrap());
    let crc = u32::from_le_bytes(footer[25..29].try_into().unwrap());
    if summary_start == 0 || crc == 0 {
        return Ok(());
    }
    let start = usize::try_from(summary_start).ok().filter(|&s| s <= footer_at).context("summary start outside the file")?;
    let covered = &file[start..file.len() - 8 - 4];
    anyhow::ensure!(crc32fast::hash(covered) == crc, "summary section checksum mismatch (corrupted)");
    Ok(())
}

/// The compressed bytes, compression, decompressed size and CRC of a chunk.
fn chunk_body<'a>(file: &'a [u8], index: &mcap::records::ChunkIndex) -> anyhow::Result<(std::borrow::Cow<'a, [u8]>, String, usize, u32)> {
    let end = index.chunk_start_offset.checked_add(index.chunk_length).context("chunk index length overflows")?;
    let (start, end) = (usize::try_from(index.chunk_start_offset)?, usize::try_from(end)?);
    let body = file.get(start.checked_add(9).context("chunk offset overflows")?..end).context("chunk index points outside the file")?;
    let parsed = guarded("chunk", || Ok(mcap::parse_record(mcap::records::op::CHUNK, body)?))?;
    let mcap::records::Record::Chunk { header, data } = parsed else {
        bail!("chunk index does not point at a chunk");
    };
    anyhow::ensure!(
        header.uncompressed_size == index.uncompressed_size && header.uncompressed_size <= MAX_CHUNK_BYTES,
        "chunk size {} disagrees with its index ({}) or is too large",
        header.uncompressed_size,
        index.uncompressed_size
    );
    Ok((data, header.compression, header.uncompressed_size as usize, header.uncompressed_crc))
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
    let (data, compression, size, crc) = chunk_body(file, index)?;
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
        // The chunk's CRC below covers the output; the frame's own checksum only where the
        // chunk has none.
        "lz4" => crate::lz4_frame::decompress_into(&data, out, crc == 0)?,
        other => bail!("unsupported chunk compression {other:?}"),
    }
    // The writer's CRC of the decompressed chunk: a flipped byte anywhere in it is an error,
    // never a silently different record.
    anyhow::ensure!(crc == 0 || crc32fast::hash(out) == crc, "chunk checksum mismatch (corrupted)");
    // A message record: opcode (1), length (8), channel id (2), sequence (4), log and publish
    // times (8 + 8), then the payload.
    let chunk = &*out;
    let at = usize::try_from(entry.offset).ok().filter(|&a| a < chunk.len()).context("message offset outside its chunk")?;
    let head = chunk.get(at..at + 9).context("message offset outside its chunk")?;
    anyhow::ensure!(head[0] == mcap::records::op::MESSAGE, "message index points at opcode {:#x}", head[0]);
    let len = usize::try_from(u64::from_le_bytes(head[1..9].try_into().unwrap())).ok().filter(|&l| l <= chunk.len() - at - 9);
    let len = len.context("message runs past its chunk")?;
    let record = &chunk[at + 9..at + 9 + len];
    anyhow::ensure!(len >= 22, "message record of {len} bytes is too short");
    anyhow::ensure!(u64::from_le_bytes(record[6..14].try_into().unwrap()) == entry.log_time, "message log time disagrees with its index");
    Ok(at + 9 + 22..at + 9 + len)
}

fn chunk_message(
    file: &[u8],
    index: &mcap::records::ChunkIndex,
    entry: &MessageIndexEntry,
) -> anyhow::Result<(Vec<u8>, std::ops::Range<usize>)> {
    anyhow::ensure!(index.uncompressed_size <= MAX_CHUNK_BYTES, "chunk of {} bytes is too large", index.uncompressed_size);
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
    /// The file, for error messages.
    path: PathBuf,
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
        let (summary, index) = Self::index(&bytes).with_context(|| format!("{} is not a readable shard", path.display()))?;
        Ok(ShardReader { path: path.to_path_buf(), bytes, summary, index })
    }

    /// The summary and the record index, checked: the summary's CRC, and record log times that
    /// are exactly the record indices (a lost or altered index entry is an error, never a
    /// record served under another one's index).
    #[allow(clippy::type_complexity)]
    fn index(bytes: &[u8]) -> anyhow::Result<(mcap::Summary, Vec<(usize, MessageIndexEntry, Kind)>)> {
        check_summary_crc(bytes)?;
        let summary = guarded("summary", || Ok(mcap::Summary::read(bytes)?))?.context("no summary section (was it finished?)")?;
        let mut index = Vec::new();
        for (ci, chunk) in summary.chunk_indexes.iter().enumerate() {
            anyhow::ensure!(chunk.uncompressed_size <= MAX_CHUNK_BYTES, "chunk {ci} claims {} bytes", chunk.uncompressed_size);
            for (channel, entries) in guarded("message index", || Ok(summary.read_message_indexes(bytes, chunk)?))? {
                if let Some(kind) = Kind::from_topic(&channel.topic) {
                    index.extend(entries.into_iter().map(|e| (ci, e, kind)));
                }
            }
        }
        index.sort_by_key(|(_, e, _)| e.log_time);
        if let Some((i, _)) = index.iter().enumerate().find(|(i, (_, e, _))| e.log_time != *i as u64) {
            bail!("record index is inconsistent at record {i} (corrupted message index)");
        }
        Ok((summary, index))
    }

    /// The shard file this reader reads.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Context for an error about record `i`: the file and the record.
    fn at(&self, i: usize) -> String {
        format!("{}: record {i}", self.path.display())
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
            bail!("{}: record {i} out of range: the shard has {} records", self.path.display(), self.len());
        };
        let (mut chunk, range) = chunk_message(&self.bytes, &self.summary.chunk_indexes[*ci], entry).with_context(|| self.at(i))?;
        chunk.truncate(range.end);
        Ok(chunk.split_off(range.start))
    }

    /// Decompressed size of the chunk holding record `i`: the buffer [`payload_into`](Self::payload_into) needs.
    pub fn chunk_len(&self, i: usize) -> anyhow::Result<usize> {
        let Some((ci, _, _)) = self.index.get(i) else {
            bail!("{}: record {i} out of range: the shard has {} records", self.path.display(), self.len());
        };
        Ok(self.summary.chunk_indexes[*ci].uncompressed_size as usize)
    }

    /// Decompress the chunk of record `i` into `out` (of [`chunk_len`](Self::chunk_len) bytes)
    /// and return where the record's payload sits in it: readers that own a buffer (a Python
    /// `bytes` object) get the record with no copy at all.
    pub fn payload_into(&self, i: usize, out: &mut [u8]) -> anyhow::Result<std::ops::Range<usize>> {
        let Some((ci, entry, _)) = self.index.get(i) else {
            bail!("{}: record {i} out of range: the shard has {} records", self.path.display(), self.len());
        };
        chunk_message_into(&self.bytes, &self.summary.chunk_indexes[*ci], entry, out).with_context(|| self.at(i))
    }

    pub fn record(&self, i: usize) -> anyhow::Result<Record> {
        let payload = self.payload(i)?;
        guarded("record", || Record::decode(&payload)).with_context(|| self.at(i))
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
        crate::AnyRecord::decode(&self.record(i)?).with_context(|| self.at(i))
    }

    /// The hand records attached to the shard, by name.
    pub fn hands(&self) -> anyhow::Result<Vec<(String, Record)>> {
        let mut out = Vec::new();
        for idx in &self.summary.attachment_indexes {
            if let Some(name) = idx.name.strip_prefix("hands/") {
                let what = || format!("{}: hand attachment {name}", self.path.display());
                // mcap checks the attachment's CRC.
                let a = guarded("attachment", || Ok(mcap::read::attachment(&self.bytes, idx)?)).with_context(what)?;
                out.push((name.to_string(), guarded("attachment", || Record::decode(&a.data)).with_context(what)?));
            }
        }
        Ok(out)
    }

    pub fn meta(&self) -> anyhow::Result<ShardMeta> {
        for idx in &self.summary.metadata_indexes {
            if idx.name == METADATA_NAME {
                let m = guarded("metadata", || Ok(mcap::read::metadata(&self.bytes, idx)?))
                    .with_context(|| format!("{}: metadata", self.path.display()))?;
                return Ok(ShardMeta { entries: m.metadata });
            }
        }
        bail!("{}: shard has no {METADATA_NAME} metadata record", self.path.display())
    }
}
