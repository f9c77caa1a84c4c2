//! The run manifest `<run>/run.json`: every object's status per stage.
//!
//! It is written whole (atomically) when a run starts, with every object pending, and when it
//! ends. In between, each finished object appends one line to `<run>/objects.jsonl`, so the
//! cost per object stays constant however large the run, and each written shard leaves its
//! report under `<run>/units/`. [`RunManifest::load`] overlays both, which is how `status`
//! shows a run in progress, one that was killed, or one written by distributed workers
//! (`run --shard i/n`), which never write `run.json` past its first, all-pending version.

use crate::kinds::objects::StageReport;
use crate::rundir::atomic::write_atomic;
use crate::rundir::layout::Slice;
use contactforge_stages::rigid::Stats;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ObjectEntry {
    pub source: String,
    /// pending, done or failed
    pub status: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    #[serde(default)]
    pub stages: BTreeMap<String, StageReport>,
    /// Label generation per hand: attempts, acceptances, rejection reasons, IK counts.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub labels: BTreeMap<String, Stats>,
    /// It failed at a stage's time limit: its shard is redone on the next run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub timed_out: bool,
}

/// Per-item entry of a simulated kind (deformable body, garment) in the run manifest.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct JobEntry {
    pub source: String,
    /// done or failed
    pub status: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub examples: usize,
    /// Examples that ended early, with their reason.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub failed_examples: Vec<String>,
    /// Examples still moving at the horizon (written with `at_rest` false, or dropped when the
    /// recipe sets `drop_moving`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub moving: usize,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub moving_dropped: bool,
    #[serde(default)]
    pub cached: bool,
    /// It failed at its time limit: its shard is redone on the next run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub timed_out: bool,
}

/// Entries of the simulated kinds, by part (`deformables`, `cloth`), then by item id. Flattened
/// into `run.json` and the unit reports, so each part is a top-level key there.
pub type JobEntries = BTreeMap<String, BTreeMap<String, JobEntry>>;

/// Adds `more` into `into`, part by part.
pub fn merge_jobs(into: &mut JobEntries, more: &JobEntries) {
    for (part, entries) in more {
        into.entry(part.clone()).or_default().extend(entries.clone());
    }
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ShardEntry {
    pub file: String,
    pub records: usize,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RunManifest {
    pub recipe: String,
    pub recipe_name: String,
    pub recipe_hash: String,
    pub code_version: String,
    pub seed: u64,
    pub threads: usize,
    pub objects: BTreeMap<String, ObjectEntry>,
    /// Deformable (MLS-MPM) bodies under `deformables`, garments under `cloth`, when the
    /// recipe has those sections.
    #[serde(flatten)]
    pub jobs: JobEntries,
    pub shards: Vec<ShardEntry>,
    /// True once every shard of the run has been written.
    pub complete: bool,
}

impl RunManifest {
    pub fn path(run_dir: &Path) -> PathBuf {
        run_dir.join("run.json")
    }
    pub fn load(run_dir: &Path) -> anyhow::Result<RunManifest> {
        let path = Self::path(run_dir);
        let bytes = std::fs::read(&path).map_err(|e| anyhow::anyhow!("cannot read {}: {e} (is this a run directory?)", path.display()))?;
        let mut m: RunManifest =
            serde_json::from_slice(&bytes).map_err(|e| anyhow::anyhow!("{} is not a run manifest: {e}", path.display()))?;
        if !m.complete {
            m.overlay_progress(run_dir);
        }
        Ok(m)
    }

    /// What a run in progress, a killed run or the workers of a distributed run have finished
    /// so far: the per-object event logs, then the reports of written shards (which are final).
    fn overlay_progress(&mut self, run_dir: &Path) {
        let mut logs: Vec<PathBuf> =
            std::fs::read_dir(run_dir).map(|d| d.filter_map(Result::ok).map(|e| e.path()).collect()).unwrap_or_default();
        logs.retain(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("objects") && n.ends_with(".jsonl")));
        logs.sort();
        for log in logs {
            let Ok(f) = File::open(&log) else { continue };
            // A line torn by a kill does not parse and is skipped.
            for line in BufReader::new(f).lines().map_while(Result::ok) {
                if let Ok(event) = serde_json::from_str::<ObjectEvent>(&line) {
                    self.objects.insert(event.id, event.entry);
                }
            }
        }
        let reports: Vec<_> =
            crate::rundir::layout::unit_reports(run_dir).into_iter().filter(|(_, r)| r.recipe_hash == self.recipe_hash).collect();
        for (_, r) in &reports {
            self.objects.extend(r.objects.clone());
            merge_jobs(&mut self.jobs, &r.jobs);
        }
        let count = reports.first().map_or(0, |(_, r)| r.shard_count);
        if count > 0 && reports.len() == count && reports.iter().enumerate().all(|(i, (k, r))| *k == i && r.shard_count == count) {
            self.shards = reports
                .iter()
                .map(|(k, r)| ShardEntry { file: format!("shards/{}", crate::rundir::layout::Layout::file_name(*k)), records: r.records })
                .collect();
            self.complete = true;
        }
    }
    pub fn save(&self, run_dir: &Path) -> anyhow::Result<()> {
        write_atomic(&Self::path(run_dir), &serde_json::to_vec_pretty(self)?)
    }
    pub fn count(&self, status: &str) -> usize {
        self.objects.values().filter(|o| o.status == status).count()
    }
}

#[derive(Serialize, Deserialize)]
struct ObjectEvent {
    id: String,
    #[serde(flatten)]
    entry: ObjectEntry,
}

/// Append-only log of finished objects for the run in progress.
pub struct EventLog {
    file: File,
}

impl EventLog {
    /// `objects.jsonl` for a whole run, `objects-shard-<i>-of-<n>.jsonl` for one worker's slice.
    pub fn path(run_dir: &Path, slice: Option<Slice>) -> PathBuf {
        match slice {
            None => run_dir.join("objects.jsonl"),
            Some(s) => run_dir.join(format!("objects-shard-{}-of-{}.jsonl", s.index, s.count)),
        }
    }

    /// Start a fresh log (a new run reports its own objects, cached or not).
    pub fn create(run_dir: &Path, slice: Option<Slice>) -> anyhow::Result<EventLog> {
        let path = Self::path(run_dir, slice);
        let file = File::create(&path).map_err(|e| anyhow::anyhow!("cannot create {}: {e}", path.display()))?;
        Ok(EventLog { file })
    }

    pub fn append(&mut self, id: &str, entry: &ObjectEntry) -> anyhow::Result<()> {
        let mut line = serde_json::to_vec(&ObjectEvent { id: id.to_string(), entry: entry.clone() })?;
        line.push(b'\n');
        // One write per line: a kill can tear only the last line.
        self.file.write_all(&line)?;
        Ok(())
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}
