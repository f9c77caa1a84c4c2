//! Content-addressed cache of stage outputs: `<run>/cache/<stage>/<key>.json`, where the key
//! hashes the stage name, the code version, the parameters and the input hashes. Changing one
//! stage's parameters only changes the keys of that stage and those after it.

use crate::atomic::write_atomic;
use serde::{de::DeserializeOwned, Serialize};
use sha2::{Digest, Sha256};
use std::path::PathBuf;

pub const CODE_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "+cloud.3");

#[derive(Clone, Debug)]
pub struct Cache {
    root: PathBuf,
}

pub fn key(stage: &str, parts: &[&str]) -> String {
    let mut h = Sha256::new();
    for p in [stage, CODE_VERSION].iter().chain(parts) {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p.as_bytes());
    }
    hex::encode(h.finalize())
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
