//! The run manifest `<run>/run.json`: every object's status per stage, rewritten atomically
//! after each object so a killed run still shows how far it got.

use crate::atomic::write_atomic;
use crate::objects::StageReport;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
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
        serde_json::from_slice(&bytes).map_err(|e| anyhow::anyhow!("{} is not a run manifest: {e}", path.display()))
    }
    pub fn save(&self, run_dir: &Path) -> anyhow::Result<()> {
        write_atomic(&Self::path(run_dir), &serde_json::to_vec_pretty(self)?)
    }
    pub fn count(&self, status: &str) -> usize {
        self.objects.values().filter(|o| o.status == status).count()
    }
}
