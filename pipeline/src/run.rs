//! `contactforge run`: expand the recipe, run every object through the stage graph in
//! parallel, then write the shards in a fixed order from the results.

use crate::atomic::RunLock;
use crate::cloth::{self, GarmentSpec};
use crate::deformables::{self, BodyDone, BodyEntry, BodySpec};
use crate::hands::{self, LoadedHand};
use crate::labels::{example_records, hand_record, Labeler};
use crate::cache::{Cache, CODE_VERSION};
use crate::manifest::{EventLog, ObjectEntry, RunManifest, ShardEntry};
use crate::objects::{load_finished, run_object, Finished, StageKeys, Status};
use contactforge_shards::Record;
use crate::recipe::Recipe;
use crate::sources::{self, ObjectSpec};
use anyhow::Context;
use contactforge_shards::{ArticulationRecord, ObjectRecord, ShardMeta, ShardWriter};
use contactforge_stages::{articulated, seed};
use indicatif::{ProgressBar, ProgressStyle};
use rand::Rng;
use rayon::prelude::*;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

pub struct RunOptions {
    pub out: Option<PathBuf>,
    pub threads: usize,
}

pub struct RunSummary {
    pub run_dir: PathBuf,
    pub ok: usize,
    pub failed: usize,
    pub records: usize,
    pub shards: usize,
}

pub fn run(recipe_path: &Path, opts: &RunOptions) -> anyhow::Result<RunSummary> {
    let recipe = Recipe::load(recipe_path)?;
    let run_dir = opts.out.clone().unwrap_or_else(|| recipe.output.clone());
    let _lock = RunLock::acquire(&run_dir)?;
    let specs = sources::expand(&recipe)?;
    anyhow::ensure!(!specs.is_empty(), "the recipe's sources match no objects");
    let cache = Cache::new(run_dir.join("cache"));
    let threads = if opts.threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { opts.threads };

    let mut manifest = RunManifest {
        recipe: recipe_path.to_string_lossy().into_owned(),
        recipe_name: recipe.name.clone(),
        recipe_hash: recipe.hash(),
        code_version: CODE_VERSION.into(),
        seed: recipe.seed,
        threads,
        objects: specs.iter().map(|s| (s.id.clone(), ObjectEntry { source: s.source.clone(), status: "pending".into(), ..Default::default() })).collect(),
        ..Default::default()
    };
    manifest.save(&run_dir)?;
    let events = Mutex::new(EventLog::create(&run_dir)?);

    // Hands are loaded once; a broken hand config stops the run before any object work.
    let hands: Vec<LoadedHand> = match &recipe.labels {
        Some(l) => l.hands.iter().map(|h| hands::load(&recipe.base_dir.join(h), recipe.seed)).collect::<anyhow::Result<_>>()?,
        None => Vec::new(),
    };
    let labeler = recipe.labels.as_ref().map(|l| Labeler::new(&hands, l, recipe.seed));

    let progress = Progress::new(specs.len(), "objects");
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let results: Vec<(ObjectEntry, Option<StageKeys>)> = pool.install(|| {
        specs
            .par_iter()
            .map(|spec| {
                let outcome = run_object(spec, &recipe, &cache, labeler.as_ref());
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

    let mut ok: Vec<(&ObjectSpec, StageKeys)> = Vec::new();
    for (spec, (entry, keys)) in specs.iter().zip(results) {
        manifest.objects.insert(spec.id.clone(), entry);
        ok.extend(keys.map(|k| (spec, k)));
    }
    let failed = specs.len() - ok.len();

    // Deformable bodies and garments come after the objects: some bodies are those objects'
    // meshes. Each is one cached job; a failure is recorded and the run goes on.
    let mut bodies: Vec<(BodySpec, BodyDone)> = Vec::new();
    if let Some(d) = &recipe.deformables {
        let specs = deformables::bodies(&recipe, d, &ok);
        let (done, entries) = run_jobs(&pool, specs, "deformable bodies", |b| (b.id.clone(), b.source.clone()), |b| {
            deformables::label_body(b, &recipe, d, &cache)
        });
        manifest.deformables.extend(entries);
        bodies = done;
    }
    let mut garments: Vec<(GarmentSpec, BodyDone)> = Vec::new();
    if let Some(c) = &recipe.cloth {
        let specs = cloth::garments(&recipe, c)?;
        let (done, entries) = run_jobs(&pool, specs, "garments", |g| (g.id.clone(), g.source.clone()), |g| {
            cloth::label_garment(g, &recipe, c, &cache)
        });
        manifest.cloth.extend(entries);
        garments = done;
    }
    let (records, shard_entries) = write_shards(&recipe, &run_dir, &cache, &hands, &ok, &bodies, &garments, specs.len(), failed)?;
    manifest.shards = shard_entries;
    manifest.complete = true;
    manifest.save(&run_dir)?;
    let summary = RunSummary { run_dir, ok: ok.len(), failed, records, shards: manifest.shards.len() };
    if summary.ok == 0 {
        anyhow::bail!("all {} objects failed; see {}", specs.len(), RunManifest::path(&summary.run_dir).display());
    }
    Ok(summary)
}

/// Sizes for one object: the recipe's list, or sorted uniform draws from the object's seed.
pub fn scales_for(recipe: &Recipe, object_id: &str) -> Vec<f64> {
    if let Some(v) = &recipe.scales.values {
        return v.clone();
    }
    let mut rng = seed::rng(seed::derive(recipe.seed, &[object_id, "scales"]));
    let mut s: Vec<f64> = (0..recipe.scales.count).map(|_| rng.random_range(recipe.scales.min..=recipe.scales.max)).collect();
    s.sort_by(f64::total_cmp);
    s
}

fn object_records(recipe: &Recipe, spec: &ObjectSpec, f: &Finished) -> Vec<ObjectRecord> {
    let p = &f.prepared;
    let object_seed = seed::derive(recipe.seed, &[&spec.id]);
    let mut piece_vertex_start = vec![0u32];
    let mut piece_face_start = vec![0u32];
    for piece in &f.pieces {
        piece_vertex_start.push(piece_vertex_start.last().unwrap() + piece.vertices.len() as u32);
        piece_face_start.push(piece_face_start.last().unwrap() + piece.faces.len() as u32);
    }
    scales_for(recipe, &spec.id)
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            let mass = p.mass_unit.scaled(s);
            let f32s = |v: &[[f64; 3]]| v.iter().map(|q| q.map(|c| (c * s) as f32)).collect::<Vec<_>>();
            ObjectRecord {
                object_id: spec.id.clone(),
                source: spec.source.clone(),
                source_hash: f.source_hash.clone(),
                mesh_hash: p.mesh_hash.clone(),
                remesh_route: p.route.as_str().to_string(),
                seed: object_seed,
                scale_index: i as u32,
                scale_m: s,
                density: recipe.objects.density,
                mass_kg: mass.volume * recipe.objects.density,
                volume_m3: mass.volume,
                inertia: std::array::from_fn(|k| mass.inertia_unit_density[k / 3][k % 3] * recipe.objects.density),
                norm_center: p.similarity.center,
                norm_factor: p.similarity.factor,
                com_unit: p.com_unit,
                points: f32s(&f.cloud.cloud.points),
                normals: f.cloud.cloud.normals.iter().map(|n| n.map(|c| c as f32)).collect(),
                region_ids: f.cloud.regions.clone(),
                mesh_vertices: f32s(&p.mesh.vertices),
                mesh_faces: p.mesh.faces.clone(),
                piece_vertices: f.pieces.iter().flat_map(|m| f32s(&m.vertices)).collect(),
                piece_faces: f.pieces.iter().flat_map(|m| m.faces.clone()).collect(),
                piece_vertex_start: piece_vertex_start.clone(),
                piece_face_start: piece_face_start.clone(),
                articulation: p.articulation.as_ref().map(|a| {
                    let a = a.scaled(s);
                    let rho = recipe.objects.density;
                    ArticulationRecord {
                        joint_kind: a.joint.kind.as_str().to_string(),
                        joint_axis: a.joint.axis,
                        joint_origin: a.joint.origin,
                        joint_range: a.joint.range,
                        joint_inertia: articulated::joint_inertia(&a.joint, &a.part, rho),
                        part_mass_kg: a.part.volume * rho,
                        part_com: a.part.center_of_mass,
                        part_inertia: std::array::from_fn(|k| a.part.inertia_unit_density[k / 3][k % 3] * rho),
                        part_ids: f.cloud.part_ids.clone(),
                    }
                }),
            }
        })
        .collect()
}

/// Write the shards in object-id order, reading each object's outputs back from the cache, so
/// memory holds one shard's records at a time.
fn write_shards(
    recipe: &Recipe,
    run_dir: &Path,
    cache: &Cache,
    hands: &[LoadedHand],
    ok: &[(&ObjectSpec, StageKeys)],
    bodies: &[(BodySpec, BodyDone)],
    garments: &[(GarmentSpec, BodyDone)],
    objects_total: usize,
    objects_failed: usize,
) -> anyhow::Result<(usize, Vec<ShardEntry>)> {
    let dir = run_dir.join("shards");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mpm_total: usize = bodies.iter().map(|(_, b)| b.examples).sum();
    let cloth_total: usize = garments.iter().map(|(_, g)| g.examples).sum();
    let records_total: usize = ok.iter().map(|(spec, keys)| scales_for(recipe, &spec.id).len() + keys.labels.iter().flat_map(|k| &k.counts).sum::<usize>()).sum::<usize>() + mpm_total + cloth_total;
    let examples_total: usize = ok.iter().map(|(_, keys)| keys.labels.iter().flat_map(|k| &k.counts).sum::<usize>()).sum();
    let hand_records: Vec<(String, Record)> = hands.iter().map(|h| (h.model.name.clone(), hand_record(h).to_record())).collect();
    // An object record and the examples at its scale form a group that is never split, so every
    // shard can be read on its own. Shards take whole groups up to `shard_size` records (a
    // bigger group gets a shard of its own).
    // Deformable examples carry their own cloud, so each is a group of one, after the objects.
    let group_sizes: Vec<usize> = ok
        .iter()
        .flat_map(|(spec, keys)| (0..scales_for(recipe, &spec.id).len()).map(move |i| 1 + keys.labels.iter().map(|k| k.counts[i]).sum::<usize>()))
        .chain(std::iter::repeat_n(1, mpm_total + cloth_total))
        .collect();
    let mut plan: Vec<usize> = Vec::new(); // groups per shard
    let (mut groups_in, mut records_in) = (0, 0);
    for &size in &group_sizes {
        if records_in > 0 && records_in + size > recipe.shard_size {
            plan.push(groups_in);
            (groups_in, records_in) = (0, 0);
        }
        groups_in += 1;
        records_in += size;
    }
    if groups_in > 0 {
        plan.push(groups_in);
    }
    let shard_count = plan.len();
    let recipe_hash = recipe.hash();
    let mut entries = Vec::new();
    let mut pending: std::collections::VecDeque<Vec<Record>> = std::collections::VecDeque::new();
    let mut objects = ok.iter();
    let mut bodies_left = bodies.iter();
    let mut garments_left = garments.iter();
    let mut first = 0u64;
    for (k, &groups) in plan.iter().enumerate() {
        while pending.len() < groups {
            let Some((spec, keys)) = objects.next() else {
                if let Some((body, done)) = bodies_left.next() {
                    let d = recipe.deformables.as_ref().expect("bodies come from the deformables section");
                    let labels = deformables::load(cache, &done.key).with_context(|| format!("body {}", body.id))?;
                    for r in deformables::records(body, &d.params, &labels) {
                        pending.push_back(vec![r.to_record()]);
                    }
                    continue;
                }
                let Some((garment, done)) = garments_left.next() else { break };
                let c = recipe.cloth.as_ref().expect("garments come from the cloth section");
                let labels = cloth::load(cache, &done.key).with_context(|| format!("garment {}", garment.id))?;
                for r in cloth::records(garment, recipe, c, &labels) {
                    pending.push_back(vec![r.to_record()]);
                }
                continue;
            };
            let f = load_finished(cache, keys).with_context(|| format!("object {}", spec.id))?;
            let object_seed = seed::derive(recipe.seed, &[&spec.id]);
            // Each object record is followed by the examples at its scale, hand by hand.
            for (i, object) in object_records(recipe, spec, &f).iter().enumerate() {
                let mut group = vec![object.to_record()];
                let examples = example_records(hands, &keys.labels, cache, &spec.id, object_seed, i, &f.cloud.cloud.points, &f.cloud.regions, &f.cloud.part_ids, object.scale_m)?;
                group.extend(examples.iter().map(|e| e.to_record()));
                pending.push_back(group);
            }
        }
        let chunk: Vec<Record> = pending.drain(..groups.min(pending.len())).flatten().collect();
        let name = format!("shard-{k:05}.mcap");
        let mut meta = ShardMeta::default();
        let mut put = |key: &str, v: String| {
            meta.entries.insert(key.into(), v);
        };
        put("recipe_name", recipe.name.clone());
        put("recipe_hash", recipe_hash.clone());
        put("code_version", CODE_VERSION.into());
        put("seed", recipe.seed.to_string());
        put("shard_index", k.to_string());
        put("shard_count", shard_count.to_string());
        put("records", chunk.len().to_string());
        put("first_index", first.to_string());
        put("records_total", records_total.to_string());
        put("examples_total", examples_total.to_string());
        put("mpm_examples_total", mpm_total.to_string());
        put("cloth_examples_total", cloth_total.to_string());
        put("hands", hands.iter().map(|h| h.model.name.clone()).collect::<Vec<_>>().join(","));
        put("objects_total", objects_total.to_string());
        put("objects_ok", ok.len().to_string());
        put("objects_failed", objects_failed.to_string());
        ShardWriter::write(&dir.join(&name), &meta, first, &chunk, &hand_records)?;
        entries.push(ShardEntry { file: format!("shards/{name}"), records: chunk.len() });
        first += chunk.len() as u64;
    }
    // Shards left from an earlier, larger run of this directory would mix into readers' globs.
    for entry in std::fs::read_dir(&dir)?.filter_map(Result::ok) {
        let name = entry.file_name().to_string_lossy().into_owned();
        let wanted = entries.iter().any(|e| e.file == format!("shards/{name}"));
        if name.starts_with("shard-") && !wanted {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    Ok((records_total, entries))
}

/// Runs one cached job per spec in parallel with progress, and returns the finished ones with
/// the manifest entry of every spec (failures keep their reason; the run goes on).
fn run_jobs<S: Send>(
    pool: &rayon::ThreadPool,
    specs: Vec<S>,
    noun: &'static str,
    names: impl Fn(&S) -> (String, String) + Sync,
    job: impl Fn(&S) -> anyhow::Result<BodyDone> + Sync,
) -> (Vec<(S, BodyDone)>, Vec<(String, BodyEntry)>) {
    let progress = Progress::new(specs.len(), noun);
    let results: Vec<(S, anyhow::Result<BodyDone>)> = pool.install(|| {
        specs
            .into_par_iter()
            .map(|s| {
                let r = job(&s);
                let status = match &r {
                    Ok(done) if done.cached => "cached",
                    Ok(_) => "done",
                    Err(_) => "failed",
                };
                let reason = r.as_ref().err().map(|e| format!("{e:#}"));
                let (id, source) = names(&s);
                progress.finished(&id, &source, status, reason.as_deref());
                (s, r)
            })
            .collect()
    });
    progress.done();
    let mut done = Vec::new();
    let mut entries = Vec::new();
    for (s, r) in results {
        let (id, source) = names(&s);
        let mut entry = BodyEntry { source, ..Default::default() };
        match r {
            Ok(d) => {
                entry.status = "done".into();
                entry.examples = d.examples;
                entry.cached = d.cached;
                entry.failed_examples = d.failures.iter().map(|(i, why)| format!("example {i}: {why}")).collect();
                done.push((s, d));
            }
            Err(e) => {
                entry.status = "failed".into();
                entry.reason = Some(format!("{e:#}"));
            }
        }
        entries.push((id, entry));
    }
    (done, entries)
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
                ProgressStyle::with_template(&format!("{{spinner}} {noun} [{{bar:30}}] {{pos}}/{{len}}  {{per_sec}}  elapsed {{elapsed}}  ETA {{eta}}  {{msg}}"))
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
                eprintln!("[{}/{}] {id} {status}  ({:.2} {}/s, ETA {:.0} s)", *done, self.total, *done as f64 / elapsed.max(1e-9), self.noun, eta);
            }
        }
    }

    fn done(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
