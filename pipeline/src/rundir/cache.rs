//! Content-addressed cache of stage outputs: `<run>/cache/<stage>/<key>.json`, where the key
//! hashes the stage name, that stage's code version, the parameters and the input hashes.
//! Changing one stage's parameters or code only changes the keys of that stage and of those
//! that read its output (their keys hold its key or its output's hash), never the others: a
//! new cloud stage reuses every cached remesh and CoACD result.

use crate::rundir::atomic::write_atomic;
use serde::{de::DeserializeOwned, Serialize};
use sha2::{Digest, Sha256};
use std::path::PathBuf;

/// Code version of each cached stage. Bump a stage's number whenever its output can differ for
/// the same inputs; only that stage and the stages downstream of it are recomputed.
pub const STAGE_VERSIONS: [(&str, u32); 7] =
    [("load", 1), ("prepare", 5), ("decompose", 1), ("cloud", 5), ("labels", 4), ("mpm", 3), ("cloth", 5)];

/// The code version written into shards and run manifests: the package version plus every
/// stage version that differs from 1, so a shard says which stage code made it (and a shard
/// of older code is rewritten on resume).
pub const CODE_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "+prepare.5.cloud.5.labels.4.mpm.3.cloth.5");

/// The version of `stage`'s code (panics on a stage not in [`STAGE_VERSIONS`]: a new stage
/// must be listed there).
pub fn stage_version(stage: &str) -> u32 {
    let version = STAGE_VERSIONS
        .iter()
        .find(|(s, _)| *s == stage)
        .map(|(_, v)| *v)
        .unwrap_or_else(|| panic!("stage `{stage}` has no entry in STAGE_VERSIONS"));
    // Test hook: `CONTACTFORGE_BUMP_STAGE=cloud` runs as if the cloud stage's version had been
    // bumped, so a test can see what a version bump recomputes.
    let bumped = std::env::var("CONTACTFORGE_BUMP_STAGE").is_ok_and(|s| s == stage);
    version + u32::from(bumped)
}

pub fn key(stage: &str, parts: &[&str]) -> String {
    key_at(stage, stage_version(stage), parts)
}

/// [`key`] for a given stage version (tests bump one version to see what is recomputed).
pub fn key_at(stage: &str, version: u32, parts: &[&str]) -> String {
    let mut h = Sha256::new();
    let version = format!("{}.{version}", env!("CARGO_PKG_VERSION"));
    for p in [stage, version.as_str()].iter().chain(parts) {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p.as_bytes());
    }
    hex::encode(h.finalize())
}

#[derive(Clone, Debug)]
pub struct Cache {
    root: PathBuf,
}

impl Cache {
    pub fn new(root: PathBuf) -> Cache {
        Cache { root }
    }

    fn path(&self, stage: &str, key: &str) -> PathBuf {
        self.root.join(stage).join(format!("{key}.json"))
    }

    pub fn contains(&self, stage: &str, key: &str) -> bool {
        self.path(stage, key).is_file()
    }

    pub fn get<T: DeserializeOwned>(&self, stage: &str, key: &str) -> Option<T> {
        let bytes = std::fs::read(self.path(stage, key)).ok()?;
        serde_json::from_slice(&bytes).ok()
    }

    pub fn put<T: Serialize>(&self, stage: &str, key: &str, value: &T) -> anyhow::Result<()> {
        write_atomic(&self.path(stage, key), &serde_json::to_vec(value)?)
    }

    /// Cached value, or compute, store and return it.
    pub fn get_or<T: Serialize + DeserializeOwned>(
        &self,
        stage: &str,
        key: &str,
        compute: impl FnOnce() -> anyhow::Result<T>,
    ) -> anyhow::Result<(T, bool)> {
        if let Some(v) = self.get(stage, key) {
            return Ok((v, true));
        }
        let v = compute()?;
        self.put(stage, key, &v)?;
        Ok((v, false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_code_version_names_every_stage_version_above_one() {
        let suffix: Vec<String> = STAGE_VERSIONS.iter().filter(|(_, v)| *v > 1).map(|(s, v)| format!("{s}.{v}")).collect();
        assert_eq!(CODE_VERSION, format!("{}+{}", env!("CARGO_PKG_VERSION"), suffix.join(".")));
    }

    #[test]
    fn a_stage_version_changes_that_stage_s_keys_only() {
        let parts = ["mesh-hash", "params"];
        assert_eq!(key("cloud", &parts), key_at("cloud", stage_version("cloud"), &parts));
        assert_ne!(key("cloud", &parts), key_at("cloud", stage_version("cloud") + 1, &parts));
        assert_ne!(key("cloud", &parts), key("decompose", &parts));
    }
}
