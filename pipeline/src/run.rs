//! `contactforge run`: expand the recipe, run every object through the stage graph in
//! parallel, then write the shards in a fixed order from the results.

use crate::input::hands::{self, LoadedHand};
use crate::input::recipe::Recipe;
use crate::input::sources::{self, ObjectSpec};
use crate::kinds::objects::{load_finished, object_records, run_object, ObjectSeeds, StageKeys, Status};
use crate::kinds::rigid::{example_records, hand_record, Labeler};
use crate::kinds::{self, JobDone, Simulated};
use crate::rundir::atomic::RunLock;
use crate::rundir::cache::{Cache, CODE_VERSION};
use crate::rundir::layout::{Layout, Part, Slice, UnitReport};
use crate::rundir::manifest::{merge_jobs, EventLog, JobEntry, ObjectEntry, RunManifest, ShardEntry};
use anyhow::Context;
use contactforge_shards::{Record, ShardMeta, ShardWriter};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

pub struct RunOptions {
    pub out: Option<PathBuf>,
    pub threads: usize,
    /// Which shards this process computes (`--shard i/n`); the whole run by default.
    pub slice: Slice,
}

pub struct RunSummary {
    pub run_dir: PathBuf,
    pub ok: usize,
    pub failed: usize,
    pub records: usize,
    pub shards: usize,
    /// Shards of this slice that were already written and were skipped.
    pub skipped: usize,
}

pub fn run(recipe_path: &Path, opts: &RunOptions) -> anyhow::Result<RunSummary> {
    let recipe = Recipe::load(recipe_path)?;
    let run_dir = opts.out.clone().unwrap_or_else(|| recipe.output.clone());
    let slice = opts.slice;
    let _lock = if slice.is_whole() { RunLock::acquire(&run_dir)? } else { RunLock::acquire_slice(&run_dir, &slice.to_string())? };
    let specs = sources::expand(&recipe)?;
    let simulated = kinds::simulated(&recipe, &specs)?;
    // Any non-empty set of parts makes a run: objects, deformable bodies, garments.
    let simulated_items: usize = simulated.iter().map(|k| k.count()).sum();
    if specs.is_empty() && simulated_items == 0 {
        anyhow::bail!("the recipe makes nothing: its sources match no objects and it asks for no ropes or garments");
    }
    if specs.is_empty() && !recipe.sources.is_empty() {
        eprintln!("warning: the recipe's sources match no objects; making only its deformable bodies and garments");
    }
    let parts: Vec<_> = simulated.iter().map(|k| (k.part(), k.count(), k.records_per_item())).collect();
    let layout = Layout::new(&recipe, specs.len(), &parts);
    let recipe_hash = recipe.hash();
    let cache = Cache::new(run_dir.join("cache"));
    let threads = if opts.threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { opts.threads };

    let (mut reports, todo) = finished_shards(&run_dir, &layout, slice, &recipe_hash);
    let skipped = reports.len();
    if skipped > 0 {
        eprintln!("{skipped} of this run's shards are already written; skipping their work");
    }
    let items = |part: Part| -> Vec<usize> {
        todo.iter().map(|&k| &layout.units[k]).filter(|u| u.part == part).flat_map(|u| u.items.clone()).collect()
    };

    let mut manifest = RunManifest {
        recipe: recipe_path.to_string_lossy().into_owned(),
        recipe_name: recipe.name.clone(),
        recipe_hash: recipe_hash.clone(),
        code_version: CODE_VERSION.into(),
        seed: recipe.seed,
        threads,
        objects: specs
            .iter()
            .map(|s| (s.id.clone(), ObjectEntry { source: s.source.clone(), status: "pending".into(), ..Default::default() }))
            .collect(),
        ..Default::default()
    };
    // Workers of a distributed run share one directory: only a whole run owns `run.json`,
    // and workers write it once, with everything pending, for `status` to start from.
    if slice.is_whole() || !RunManifest::path(&run_dir).exists() {
        manifest.save(&run_dir)?;
    }
    let events = Mutex::new(EventLog::create(&run_dir, (!slice.is_whole()).then_some(slice))?);

    // Hands are loaded once; a broken hand config stops the run before any object work.
    let hands = load_hands(&recipe)?;
    let labeler = recipe.rigid.as_ref().map(|l| Labeler::new(&hands, l));

    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let objects = run_objects(&pool, items(Part::Objects), &specs, &recipe, &cache, labeler.as_ref(), &events);

    // Simulated items (deformable bodies, garments): each is one cached job; a failure is
    // recorded and the run goes on.
    let jobs: Vec<Jobs> =
        simulated.iter().enumerate().map(|(i, kind)| run_jobs(&pool, items(Part::Simulated(i)), kind.as_ref(), &cache)).collect();

    let writer = UnitWriter {
        recipe: &recipe,
        recipe_hash: &recipe_hash,
        run_dir: &run_dir,
        cache: &cache,
        hands: &hands,
        layout: &layout,
        specs: &specs,
        simulated: &simulated,
    };
    let hand_records: Vec<(String, Record)> = hands.iter().map(|h| (h.model.name.clone(), hand_record(h).to_record())).collect();
    for &k in &todo {
        let report = writer.write(k, &objects, &jobs, &hand_records)?;
        reports.insert(k, report);
    }

    let ok = reports.values().flat_map(|r| r.objects.values()).filter(|o| o.status == "done").count();
    let failed = reports.values().flat_map(|r| r.objects.values()).filter(|o| o.status == "failed").count();
    let records = reports.values().map(|r| r.records).sum();
    let summary = RunSummary { run_dir: run_dir.clone(), ok, failed, records, shards: reports.len(), skipped };
    if slice.is_whole() {
        for r in reports.values() {
            manifest.objects.extend(r.objects.clone());
            merge_jobs(&mut manifest.jobs, &r.jobs);
        }
        manifest.shards =
            reports.iter().map(|(&k, r)| ShardEntry { file: format!("shards/{}", Layout::file_name(k)), records: r.records }).collect();
        manifest.complete = true;
        manifest.save(&run_dir)?;
        remove_leftovers(&run_dir, layout.len());
        if ok == 0 && !specs.is_empty() {
            anyhow::bail!("all {} objects failed; see {}", specs.len(), RunManifest::path(&run_dir).display());
        }
    }
    Ok(summary)
}

/// Shards of this slice already written for this recipe and code (their reports stand in for
/// their work), and the shards still to do.
fn finished_shards(run_dir: &Path, layout: &Layout, slice: Slice, recipe_hash: &str) -> (BTreeMap<usize, UnitReport>, Vec<usize>) {
    let mut reports: BTreeMap<usize, UnitReport> = BTreeMap::new();
    let mut todo: Vec<usize> = Vec::new();
    for k in (0..layout.len()).filter(|&k| slice.owns(k)) {
        match UnitReport::finished(run_dir, k, recipe_hash, layout.len()) {
            Some(r) => {
                reports.insert(k, r);
            }
            None => todo.push(k),
        }
    }
    (reports, todo)
}

/// The recipe's hands, checked against its contact counts, with their config warnings printed.
fn load_hands(recipe: &Recipe) -> anyhow::Result<Vec<LoadedHand>> {
    let hands: Vec<LoadedHand> = match &recipe.rigid {
        Some(l) => l.hands.iter().map(|h| hands::load(&recipe.base_dir.join(h))).collect::<anyhow::Result<_>>()?,
        None => Vec::new(),
    };
    if let Some(counts) = recipe.rigid.as_ref().and_then(|l| l.params.contacts.as_ref()) {
        for h in &hands {
            anyhow::ensure!(
                counts.most() <= h.model.tips.len(),
                "rigid.params.contacts: asks for examples with {} contacts, but hand {} ({}) has only {} fingertips",
                counts.most(),
                h.model.name,
                h.urdf.display(),
                h.model.tips.len()
            );
        }
    }
    for h in &hands {
        for w in &h.model.warnings {
            eprintln!("warning: hand {} ({}): {w}", h.model.name, h.urdf.display());
        }
    }
    Ok(hands)
}

/// Every object of `items` through its stage graph in parallel, with progress and an event
/// line per finished object; a failed object keeps its reason and the run goes on.
fn run_objects(
    pool: &rayon::ThreadPool,
    object_items: Vec<usize>,
    specs: &[ObjectSpec],
    recipe: &Recipe,
    cache: &Cache,
    labeler: Option<&Labeler>,
    events: &Mutex<EventLog>,
) -> BTreeMap<usize, (ObjectEntry, Option<StageKeys>)> {
    let hands = labeler.map_or(&[][..], |l| l.hands);
    let progress = Progress::new(object_items.len(), "objects");
    let results: Vec<(ObjectEntry, Option<StageKeys>)> = pool.install(|| {
        object_items
            .par_iter()
            .map(|&j| {
                let spec = &specs[j];
                let outcome = run_object(spec, recipe, cache, labeler);
                let mut entry = ObjectEntry {
                    source: spec.source.clone(),
                    stages: outcome.stages.iter().map(|(n, r)| (n.to_string(), r.clone())).collect(),
                    ..Default::default()
                };
                let keys = match outcome.result {
                    Ok((keys, notes)) => {
                        entry.status = "done".into();
                        entry.labels = keys.labels.iter().map(|k| (hands[k.hand].model.name.clone(), k.stats.clone())).collect();
                        entry.notes = notes;
                        let cached = outcome.stages.iter().all(|(_, r)| r.status != Status::Done);
                        progress.finished(&spec.id, &spec.source, if cached { "cached" } else { "done" }, None);
                        Some(keys)
                    }
                    Err(reason) => {
                        entry.status = "failed".into();
                        entry.reason = Some(reason.clone());
                        entry.timed_out = outcome.timed_out;
                        progress.finished(&spec.id, &spec.source, "failed", Some(&reason));
                        None
                    }
                };
                if let Err(e) = events.lock().unwrap().append(&spec.id, &entry) {
                    progress.line(&format!("warning: cannot log progress: {e:#}"));
                }
                (entry, keys)
            })
            .collect()
    });
    progress.done();
    object_items.iter().copied().zip(results).collect()
}

/// Shards (and their reports) beyond this layout, from an earlier, larger run of the directory,
/// would mix into readers' globs; temporary files are what a killed write leaves.
fn remove_leftovers(run_dir: &Path, shard_count: usize) {
    for (folder, prefix, suffix) in [("shards", "shard-", ".mcap"), ("units", "shard-", ".json")] {
        let Ok(dir) = std::fs::read_dir(run_dir.join(folder)) else { continue };
        for entry in dir.filter_map(Result::ok) {
            let name = entry.file_name().to_string_lossy().into_owned();
            let index = name.strip_prefix(prefix).and_then(|s| s.strip_suffix(suffix)).and_then(|s| s.parse::<usize>().ok());
            let stale = match index {
                Some(k) => k >= shard_count,
                None => name.starts_with(prefix) && name.contains(".tmp-"),
            };
            if stale {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

/// Everything needed to turn one unit's finished work into its shard and report.
struct UnitWriter<'a> {
    recipe: &'a Recipe,
    recipe_hash: &'a str,
    run_dir: &'a Path,
    cache: &'a Cache,
    hands: &'a [LoadedHand],
    layout: &'a Layout,
    specs: &'a [ObjectSpec],
    simulated: &'a [Box<dyn Simulated + 'a>],
}

/// One simulated kind's finished items: manifest entry and, when it finished, what it left.
type Jobs = BTreeMap<usize, (JobEntry, Option<JobDone>)>;

impl UnitWriter<'_> {
    /// Shard `k` from its items' outputs, read back from the cache; then its report. An object
    /// record is followed by the examples at its scale, hand by hand, so every shard can be
    /// read on its own; deformable examples carry their own cloud, one record each.
    fn write(
        &self,
        k: usize,
        objects: &BTreeMap<usize, (ObjectEntry, Option<StageKeys>)>,
        jobs: &[Jobs],
        hand_records: &[(String, Record)],
    ) -> anyhow::Result<UnitReport> {
        let (recipe, cache, hands) = (self.recipe, self.cache, self.hands);
        let unit = &self.layout.units[k];
        let mut report = UnitReport {
            recipe_hash: self.recipe_hash.to_string(),
            code_version: CODE_VERSION.into(),
            shard_count: self.layout.len(),
            ..Default::default()
        };
        let mut records: Vec<Record> = Vec::new();
        let mut failed = 0;
        for j in unit.items.clone() {
            match unit.part {
                Part::Objects => {
                    let spec = &self.specs[j];
                    let (entry, keys) = &objects[&j];
                    report.objects.insert(spec.id.clone(), entry.clone());
                    let Some(keys) = keys else {
                        failed += 1;
                        continue;
                    };
                    let f = load_finished(cache, keys).with_context(|| format!("object {}", spec.id))?;
                    let seeds = ObjectSeeds::new(recipe.seed, &spec.id);
                    for (i, object) in object_records(recipe, spec, &f).iter().enumerate() {
                        records.push(object.to_record());
                        let examples = example_records(
                            hands,
                            &keys.labels,
                            cache,
                            &spec.id,
                            &seeds,
                            i,
                            &f.cloud.cloud.points,
                            &f.cloud.regions,
                            &f.cloud.part_ids,
                            object.scale_m,
                        )?;
                        records.extend(examples.iter().map(|e| e.to_record()));
                    }
                }
                Part::Simulated(p) => {
                    let kind = &self.simulated[p];
                    let (entry, done) = &jobs[p][&j];
                    report.jobs.entry(kind.part().to_string()).or_default().insert(kind.item(j).0.to_string(), entry.clone());
                    let Some(done) = done else {
                        failed += 1;
                        continue;
                    };
                    records.extend(kind.records(j, done, cache)?);
                }
            }
        }
        let meta = self.shard_meta(k, records.len(), failed);
        let path = Layout::shard_path(self.run_dir, k);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        }
        ShardWriter::write(&path, &meta, &records, hand_records, recipe.foxglove, recipe.shard_compression)?;
        report.records = records.len();
        report.save(self.run_dir, k)?;
        Ok(report)
    }

    /// The metadata record of shard `k`.
    fn shard_meta(&self, k: usize, records: usize, failed: usize) -> ShardMeta {
        let (recipe, unit) = (self.recipe, &self.layout.units[k]);
        let mut meta = ShardMeta::default();
        let mut put = |key: &str, v: String| {
            meta.entries.insert(key.into(), v);
        };
        put("recipe_name", recipe.name.clone());
        put("recipe_hash", self.recipe_hash.to_string());
        put("code_version", CODE_VERSION.into());
        put("seed", recipe.seed.to_string());
        put("shard_index", k.to_string());
        put("shard_count", self.layout.len().to_string());
        put("records", records.to_string());
        put("part", self.layout.part_name(unit.part).into());
        put("items", format!("{}..{}", unit.items.start, unit.items.end));
        put("items_failed", failed.to_string());
        put("hands", self.hands.iter().map(|h| h.model.name.clone()).collect::<Vec<_>>().join(","));
        meta
    }
}

/// Runs one cached job per item of a simulated kind in parallel with progress; every item gets
/// its manifest entry (a failure keeps its reason; the run goes on) and, when it finished, what
/// it left.
fn run_jobs(pool: &rayon::ThreadPool, items: Vec<usize>, kind: &dyn Simulated, cache: &Cache) -> Jobs {
    let progress = Progress::new(items.len(), kind.noun());
    let results: Vec<(usize, anyhow::Result<JobDone>)> = pool.install(|| {
        items
            .into_par_iter()
            .map(|j| {
                let r = kind.run(j, cache);
                let status = match &r {
                    Ok(done) if done.cached => "cached",
                    Ok(_) => "done",
                    Err(_) => "failed",
                };
                let reason = r.as_ref().err().map(|e| format!("{e:#}"));
                let (id, source) = kind.item(j);
                progress.finished(id, source, status, reason.as_deref());
                (j, r)
            })
            .collect()
    });
    progress.done();
    results
        .into_iter()
        .map(|(j, r)| {
            let mut entry = JobEntry { source: kind.item(j).1.to_string(), ..Default::default() };
            let done = match r {
                Ok(d) => {
                    entry.status = "done".into();
                    entry.examples = d.examples;
                    entry.cached = d.cached;
                    entry.failed_examples = d.failures.iter().map(|(i, why)| format!("example {i}: {why}")).collect();
                    (entry.moving, entry.moving_dropped) = (d.moving, d.moving_dropped);
                    Some(d)
                }
                Err(e) => {
                    entry.status = "failed".into();
                    entry.reason = Some(format!("{e:#}"));
                    entry.timed_out = crate::kinds::objects::timed_out(&e);
                    None
                }
            };
            (j, (entry, done))
        })
        .collect()
}

/// Progress with rate and ETA: a bar on a terminal, one line per object otherwise.
struct Progress {
    bar: Option<ProgressBar>,
    noun: &'static str,
    total: usize,
    done: Mutex<usize>,
    start: Instant,
}

impl Progress {
    fn new(total: usize, noun: &'static str) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = ProgressBar::new(total as u64);
            b.set_style(
                ProgressStyle::with_template(&format!(
                    "{{spinner}} {noun} [{{bar:30}}] {{pos}}/{{len}}  {{per_sec}}  elapsed {{elapsed}}  ETA {{eta}}  {{msg}}"
                ))
                .unwrap()
                .progress_chars("=> "),
            );
            b
        });
        Progress { bar, noun, total, done: Mutex::new(0), start: Instant::now() }
    }

    fn line(&self, text: &str) {
        match &self.bar {
            Some(b) => b.println(text),
            None => eprintln!("{text}"),
        }
    }

    fn finished(&self, id: &str, source: &str, status: &str, reason: Option<&str>) {
        let mut done = self.done.lock().unwrap();
        *done += 1;
        if let Some(reason) = reason {
            self.line(&format!("FAILED {source}: {reason}"));
        }
        match &self.bar {
            Some(b) => {
                b.set_message(id.to_string());
                b.inc(1);
            }
            None => {
                let elapsed = self.start.elapsed().as_secs_f64();
                let eta = elapsed / *done as f64 * (self.total - *done) as f64;
                eprintln!(
                    "[{}/{}] {id} {status}  ({:.2} {}/s, ETA {:.0} s)",
                    *done,
                    self.total,
                    *done as f64 / elapsed.max(1e-9),
                    self.noun,
                    eta
                );
            }
        }
    }

    fn done(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
