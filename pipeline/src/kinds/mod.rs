//! The kinds of data a run makes, each a cached job per item, and how each becomes shard
//! records: objects (the object stage graph and its CoACD worker process, `objects.rs`) with
//! their rigid labels (`labels.rs`), and the simulated kinds behind [`Simulated`]: deformable
//! bodies (MLS-MPM, `deformables.rs`) and garments (cloth, `cloth.rs`).
//!
//! A new simulator is one file here implementing [`Simulated`] and one line in [`simulated`]:
//! the run schedules its items, caches their outputs, lays them out in shards and reports them
//! without knowing what they are.

pub mod cloth;
pub mod coacd_worker;
pub mod mpm;
pub mod objects;
pub mod rigid;

use crate::input::recipe::Recipe;
use crate::input::sources::ObjectSpec;
use crate::rundir::cache::Cache;
use contactforge_shards::Record;
use contactforge_stages::object::Prepared;

/// A simulated kind of item: its items come from one recipe section and are fixed before any
/// work runs; each item is one cached job; a finished job becomes shard records.
pub trait Simulated: Sync {
    /// Its name in shard metadata (`part`), in `run.json` and in the unit reports.
    fn part(&self) -> &'static str;
    /// What progress lines call its items.
    fn noun(&self) -> &'static str;
    /// How many records one item makes when every example succeeds (it sizes the shards).
    fn records_per_item(&self) -> usize;
    fn count(&self) -> usize;
    /// How many items a run would have with the counts `plan` assumes (`--objects`, `--garments`).
    fn planned_len(&self, _assumed: &Assumed) -> usize {
        self.count()
    }
    /// Id and source (as the recipe wrote it) of item `j`.
    fn item(&self, j: usize) -> (&str, &str);
    /// Computes item `j`, or finds it in the cache.
    fn run(&self, j: usize, cache: &Cache) -> anyhow::Result<JobDone>;
    /// The shard records of a finished item, from the cache.
    fn records(&self, j: usize, done: &JobDone, cache: &Cache) -> anyhow::Result<Vec<Record>>;
    /// `plan`: the most examples `items` items make, and a line saying what they are.
    fn plan_examples(&self, items: usize, assumed: &Assumed) -> (usize, String);
    /// `plan`: the CPU-seconds one item costs, timed once on the plan's proxy object (its
    /// prepared mesh), and a line saying what was timed.
    fn plan_cost(&self, proxy: &Prepared) -> anyhow::Result<(f64, String)>;
}

/// The counts `plan` works with: recipe objects, and garment files when `--garments` says how
/// many there will be (`None`: the files the glob matches now).
pub struct Assumed {
    pub objects: usize,
    pub garment_files: Option<usize>,
}

/// What a finished simulated item leaves for the shard writer: its cache key and example count.
pub struct JobDone {
    pub key: String,
    pub examples: usize,
    /// Examples that ended early, with their reason.
    pub failures: Vec<(u32, String)>,
    /// Examples still moving at the horizon, and whether the recipe drops them
    /// (`drop_moving`); `examples` counts what is written.
    pub moving: usize,
    pub moving_dropped: bool,
    pub cached: bool,
}

impl JobDone {
    /// A finished item whose examples ended at rest or not (`at_rest`, one per example), with
    /// the recipe's `drop_moving`: the written count leaves out the moving ones it drops.
    pub fn new(key: String, at_rest: impl Iterator<Item = bool>, failures: Vec<(u32, String)>, drop_moving: bool, cached: bool) -> JobDone {
        let (mut examples, mut moving) = (0, 0);
        for rest in at_rest {
            moving += usize::from(!rest);
            examples += usize::from(written(rest, drop_moving));
        }
        JobDone { key, examples, failures, moving, moving_dropped: drop_moving, cached }
    }
}

/// Whether an example goes into the shards: every one does, unless the recipe drops those
/// still moving at the horizon (`drop_moving`).
pub fn written(at_rest: bool, drop_moving: bool) -> bool {
    at_rest || !drop_moving
}

/// The simulated kinds a recipe asks for, in layout order (after the objects).
pub fn simulated<'r>(recipe: &'r Recipe, objects: &[ObjectSpec]) -> anyhow::Result<Vec<Box<dyn Simulated + 'r>>> {
    let mut out: Vec<Box<dyn Simulated + 'r>> = Vec::new();
    if let Some(d) = &recipe.mpm {
        out.push(Box::new(mpm::Bodies::new(recipe, d, objects)));
    }
    if let Some(c) = &recipe.cloth {
        out.push(Box::new(cloth::Garments::new(recipe, c)?));
    }
    Ok(out)
}
