//! Which work goes into which shard, decided before any work runs.
//!
//! A shard is the unit of work: shard `k` holds a fixed, contiguous range of the run's objects
//! (in id order), deformable bodies or garments, and nothing in it depends on any other shard.
//! That is what lets `run --shard i/n` compute shards `k ≡ i (mod n)` on one machine of many
//! and still produce files byte-identical to a single-machine run: every shard's bytes are a
//! function of the recipe, the code version and its own range only.

use crate::input::recipe::Recipe;
use crate::rundir::atomic::write_atomic;
use crate::rundir::cache::CODE_VERSION;
use crate::rundir::manifest::{JobEntries, ObjectEntry};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Which items a shard holds: objects, or the items of the `i`-th simulated kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Objects,
    Simulated(usize),
}

/// One shard's share of the work: a range of one part's items.
#[derive(Clone, Debug)]
pub struct Unit {
    pub part: Part,
    pub items: Range<usize>,
}

pub struct Layout {
    pub units: Vec<Unit>,
    /// Names of the simulated parts (shard metadata `part`), by index.
    simulated: Vec<&'static str>,
}

impl Layout {
    /// Objects come first, then each simulated kind's items (`(name, items, records per
    /// item)`, in order). Each part is cut into ranges whose record count stays within
    /// `shard_size` when every label succeeds (one item at least), so a shard's contents never
    /// wait on how another shard turned out.
    pub fn new(recipe: &Recipe, objects: usize, simulated: &[(&'static str, usize, usize)]) -> Layout {
        let hands = recipe.rigid.as_ref().map_or(0, |l| l.hands.len());
        let examples = recipe.rigid.as_ref().map_or(0, |l| l.params.examples);
        let scales = recipe.scales.values.as_ref().map_or(recipe.scales.count, Vec::len);
        let per_object = scales * (1 + hands * examples);
        let parts = std::iter::once((Part::Objects, objects, per_object))
            .chain(simulated.iter().enumerate().map(|(i, &(_, count, each))| (Part::Simulated(i), count, each)));
        let mut units = Vec::new();
        for (part, count, records_each) in parts {
            let step = (recipe.shard_size / records_each.max(1)).max(1);
            let mut start = 0;
            while start < count {
                let end = (start + step).min(count);
                units.push(Unit { part, items: start..end });
                start = end;
            }
        }
        Layout { units, simulated: simulated.iter().map(|s| s.0).collect() }
    }

    /// The part's name in shard metadata: `objects`, or the simulated kind's name.
    pub fn part_name(&self, part: Part) -> &'static str {
        match part {
            Part::Objects => "objects",
            Part::Simulated(i) => self.simulated[i],
        }
    }

    pub fn len(&self) -> usize {
        self.units.len()
    }

    /// No shards at all (a recipe whose sources match nothing).
    pub fn is_empty(&self) -> bool {
        self.units.is_empty()
    }

    pub fn file_name(k: usize) -> String {
        format!("shard-{k:05}.mcap")
    }

    pub fn shard_path(run_dir: &Path, k: usize) -> PathBuf {
        run_dir.join("shards").join(Self::file_name(k))
    }
}

/// `--shard i/n`: this process computes the shards `k` with `k % n == i`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slice {
    pub index: usize,
    pub count: usize,
}

impl Slice {
    pub const WHOLE: Slice = Slice { index: 0, count: 1 };

    pub fn owns(self, k: usize) -> bool {
        k % self.count == self.index
    }

    pub fn is_whole(self) -> bool {
        self.count == 1
    }
}

impl std::str::FromStr for Slice {
    type Err = String;
    fn from_str(s: &str) -> Result<Slice, String> {
        let bad = || format!("{s:?} is not i/n (e.g. 0/4: the first of 4 workers; i counts from 0 and is below n)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Slice { index, count })
    }
}

impl std::fmt::Display for Slice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What a written shard reports about its items, kept next to the run as
/// `<run>/units/shard-<k>.json`. With the shard file it marks the unit finished: a later run
/// (or another worker's retry) skips it and takes the report from here.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct UnitReport {
    pub recipe_hash: String,
    pub code_version: String,
    pub shard_count: usize,
    pub records: usize,
    #[serde(default)]
    pub objects: BTreeMap<String, ObjectEntry>,
    /// The simulated kinds' items, by part.
    #[serde(flatten)]
    pub jobs: JobEntries,
}

impl UnitReport {
    pub fn path(run_dir: &Path, k: usize) -> PathBuf {
        run_dir.join("units").join(format!("shard-{k:05}.json"))
    }

    pub fn save(&self, run_dir: &Path, k: usize) -> anyhow::Result<()> {
        write_atomic(&Self::path(run_dir, k), &serde_json::to_vec_pretty(self)?)
    }

    /// The report of shard `k` if that shard is already written for this recipe, code version
    /// and layout. The report is saved after the shard's rename, so a report always has its
    /// shard; the shard's own metadata is checked too, in case it was replaced by hand.
    pub fn finished(run_dir: &Path, k: usize, recipe_hash: &str, shard_count: usize) -> Option<UnitReport> {
        let report: UnitReport = serde_json::from_slice(&std::fs::read(Self::path(run_dir, k)).ok()?).ok()?;
        if report.recipe_hash != recipe_hash || report.code_version != CODE_VERSION || report.shard_count != shard_count {
            return None;
        }
        // An item that ran out of time may finish on the next try: its shard is not done.
        if report.objects.values().any(|o| o.timed_out) || report.jobs.values().flat_map(|part| part.values()).any(|j| j.timed_out) {
            return None;
        }
        let meta = contactforge_shards::ShardReader::open(&Layout::shard_path(run_dir, k)).ok()?.meta().ok()?;
        let is = |key: &str, want: &str| meta.entries.get(key).map(String::as_str) == Some(want);
        let same = is("recipe_hash", recipe_hash)
            && is("code_version", CODE_VERSION)
            && is("shard_index", &k.to_string())
            && is("shard_count", &shard_count.to_string());
        same.then_some(report)
    }
}

/// All unit reports found under a run directory, by shard index (for `status` and `report`).
pub fn unit_reports(run_dir: &Path) -> BTreeMap<usize, UnitReport> {
    let mut out = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir(run_dir.join("units")) else { return out };
    for entry in dir.filter_map(Result::ok) {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(k) = name.strip_prefix("shard-").and_then(|s| s.strip_suffix(".json")).and_then(|s| s.parse().ok()) else { continue };
        if let Some(r) = std::fs::read(entry.path()).ok().and_then(|b| serde_json::from_slice(&b).ok()) {
            out.insert(k, r);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slices_split_every_shard_to_exactly_one_worker() {
        for n in 1..6 {
            let slices: Vec<Slice> = (0..n).map(|i| format!("{i}/{n}").parse().unwrap()).collect();
            for k in 0..40 {
                assert_eq!(slices.iter().filter(|s| s.owns(k)).count(), 1);
            }
        }
        for bad in ["3/3", "1", "a/2", "0/0", "-1/2"] {
            assert!(bad.parse::<Slice>().is_err(), "{bad}");
        }
    }
}
