//! `contactforge report <run-dir>`: one static HTML page about a run — what it holds (records
//! per kind, hand, object), how its labels are distributed (forces, friction-cone use, wrenches,
//! deformable and cloth parameters), how many rigid labels re-validate, what failed — with a
//! gallery of rendered examples. Charts are inline SVG; pictures are PNGs beside the page.

use crate::rundir::atomic::write_atomic;
use crate::rundir::manifest::RunManifest;
use crate::tools::svg::{bars, escape, histogram};
use crate::tools::{inspect, render, validate};
use contactforge_shards::{AnyRecord, ClothExampleRecord, Kind, MpmExampleRecord, ObjectRecord, RigidExampleRecord, ShardReader};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

pub struct ReportOptions {
    pub run_dir: PathBuf,
    pub out: Option<PathBuf>,
    /// Pictures in the gallery.
    pub gallery: usize,
    /// Rigid examples re-validated (evenly spaced over the run).
    pub validate: usize,
    pub hands_dirs: Vec<PathBuf>,
}

/// Everything the page shows, gathered in one pass over the shards.
#[derive(Default)]
struct Stats {
    kinds: BTreeMap<&'static str, usize>,
    examples_per_hand: BTreeMap<String, usize>,
    examples_per_object: BTreeMap<String, usize>,
    scales: Vec<f64>,
    contacts_per_example: Vec<f64>,
    normal_force: Vec<f64>,
    /// |tangential| / (mu · normal) per contact: at most 1 inside the friction cone.
    cone_use: Vec<f64>,
    friction: Vec<f64>,
    wrench_force: Vec<f64>,
    wrench_torque: Vec<f64>,
    motion_mm: Vec<f64>,
    mpm_force: Vec<f64>,
    mpm_youngs: Vec<f64>,
    mpm_at_rest: (usize, usize),
    cloth_motions: BTreeMap<String, usize>,
    cloth_stretch: Vec<f64>,
    cloth_at_rest: (usize, usize),
    /// (hand, validated, reason, recovered from the heatmap alone; None: not tried)
    validation: Vec<(String, bool, Option<String>, Option<bool>)>,
    articulated: usize,
}

pub fn report(opts: &ReportOptions) -> anyhow::Result<()> {
    let manifest = RunManifest::load(&opts.run_dir)?;
    let out = opts.out.clone().unwrap_or_else(|| opts.run_dir.join("report"));
    let mut shards: Vec<PathBuf> =
        glob::glob(&opts.run_dir.join("shards/shard-*.mcap").to_string_lossy())?.filter_map(Result::ok).collect();
    shards.sort();
    anyhow::ensure!(!shards.is_empty(), "{} has no shards yet (shards/shard-*.mcap)", opts.run_dir.display());
    let readers: Vec<ShardReader> = shards.iter().map(|p| ShardReader::open(p)).collect::<anyhow::Result<_>>()?;

    // Which records get validated and drawn, evenly spaced over each kind (kinds come from
    // the channels, without decoding).
    let mut by_kind: BTreeMap<Kind, Vec<(usize, usize)>> = BTreeMap::new();
    for (s, r) in readers.iter().enumerate() {
        for i in 0..r.len() {
            if let Some(kind) = r.kind(i) {
                by_kind.entry(kind).or_default().push((s, i));
            }
        }
    }
    let positions = |kind: Kind| by_kind.get(&kind).cloned().unwrap_or_default();
    let spread = |all: Vec<(usize, usize)>, n: usize| -> Vec<(usize, usize)> {
        if all.len() <= n {
            return all;
        }
        (0..n).map(|k| all[k * all.len() / n]).collect()
    };
    let rigid = positions(Kind::RigidExample);
    let to_validate: std::collections::BTreeSet<(usize, usize)> = spread(rigid.clone(), opts.validate).into_iter().collect();
    let kinds_present: Vec<Kind> = Kind::ALL.into_iter().filter(|k| k.is_example() && !positions(*k).is_empty()).collect();
    let mut pictures: Vec<(usize, usize)> = Vec::new();
    for (n, kind) in kinds_present.iter().enumerate() {
        // The gallery is shared among the kinds present; rigid examples get the remainder.
        let share = opts.gallery / kinds_present.len() + usize::from(n < opts.gallery % kinds_present.len());
        pictures.extend(spread(positions(*kind), share));
    }
    if kinds_present.is_empty() {
        pictures = spread(positions(Kind::Object), opts.gallery);
    }

    let mut stats = Stats::default();
    let mut validator = validate::Validator::new(&opts.hands_dirs);
    for (s, reader) in readers.iter().enumerate() {
        validator.next_shard(reader, &shards[s])?;
        let name = shards[s].file_name().unwrap_or_default().to_string_lossy().into_owned();
        let mut objects: BTreeMap<(String, u32), ObjectRecord> = BTreeMap::new();
        for i in 0..reader.len() {
            match reader.any_record(i)? {
                AnyRecord::Object(o) => {
                    *stats.kinds.entry(Kind::Object.name()).or_default() += 1;
                    stats.scales.push(o.scale_m);
                    objects.insert((o.object_id.clone(), o.scale_index), o);
                }
                AnyRecord::RigidExample(e) => {
                    stats.add_rigid(&e);
                    if let (true, Some(obj)) = (to_validate.contains(&(s, i)), objects.get(&(e.object_id.clone(), e.scale_index))) {
                        stats.articulated += usize::from(e.joint.is_some());
                        validator.prepare(obj, &e);
                        let r = validator.check(&name, i, obj, &e);
                        stats.validation.push((r.hand, r.validated, r.reason, r.recovered));
                    }
                }
                AnyRecord::MpmExample(e) => stats.add_mpm(&e),
                AnyRecord::ClothExample(e) => stats.add_cloth(&e),
            }
        }
        if shards.len() >= 50 && (s + 1) % (shards.len() / 10) == 0 {
            eprintln!("read {} of {} shards", s + 1, shards.len());
        }
    }

    std::fs::create_dir_all(out.join("gallery"))?;
    let mut gallery = String::new();
    for (n, &(s, i)) in pictures.iter().enumerate() {
        let file = format!("gallery/{n:03}.png");
        let scene = inspect::scene(&readers[s], i)?;
        let mut png = Vec::new();
        render::encode_png(&render::render(&scene), &mut png)?;
        write_atomic(&out.join(&file), &png)?;
        let caption = caption(&readers[s], i, &shards[s])?;
        write!(
            gallery,
            r#"<figure><img src="{file}" alt="{c}" loading="lazy"><figcaption>{c}</figcaption></figure>"#,
            c = escape(&caption)
        )?;
    }
    let page = page(&manifest, &opts.run_dir, &shards, &stats, &gallery);
    write_atomic(&out.join("index.html"), page.as_bytes())?;
    println!(
        "wrote {} ({} shards, {} records, {} pictures, {} rigid examples re-validated)",
        out.join("index.html").display(),
        shards.len(),
        stats.kinds.values().sum::<usize>(),
        pictures.len(),
        stats.validation.len()
    );
    Ok(())
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

impl Stats {
    fn add_rigid(&mut self, e: &RigidExampleRecord) {
        *self.kinds.entry(Kind::RigidExample.name()).or_default() += 1;
        *self.examples_per_hand.entry(e.hand.clone()).or_default() += 1;
        *self.examples_per_object.entry(e.object_id.clone()).or_default() += 1;
        self.contacts_per_example.push(e.contact_points.len() as f64);
        self.friction.push(e.friction);
        for (f, n) in e.forces.iter().zip(&e.contact_normals) {
            let fn_ = f[0] * n[0] + f[1] * n[1] + f[2] * n[2];
            let ft = norm(&[f[0] - fn_ * n[0], f[1] - fn_ * n[1], f[2] - fn_ * n[2]]);
            self.normal_force.push(fn_);
            if fn_ > 0.0 && e.friction > 0.0 {
                self.cone_use.push(ft / (e.friction * fn_));
            }
        }
        self.wrench_force.push(norm(&e.wrench[..3]));
        self.wrench_torque.push(norm(&e.wrench[3..]));
        let largest = e.target_motion.iter().map(|m| norm(&m.map(f64::from))).fold(0.0, f64::max);
        self.motion_mm.push(1e3 * largest);
    }

    fn add_mpm(&mut self, e: &MpmExampleRecord) {
        *self.kinds.entry(Kind::MpmExample.name()).or_default() += 1;
        self.mpm_force.push(norm(&e.force));
        self.mpm_youngs.push(e.youngs);
        self.mpm_at_rest.0 += usize::from(e.at_rest);
        self.mpm_at_rest.1 += 1;
    }

    fn add_cloth(&mut self, e: &ClothExampleRecord) {
        *self.kinds.entry(Kind::ClothExample.name()).or_default() += 1;
        *self.cloth_motions.entry(e.motion.clone()).or_default() += 1;
        self.cloth_stretch.push(e.stretch);
        self.cloth_at_rest.0 += usize::from(e.at_rest);
        self.cloth_at_rest.1 += 1;
    }
}

fn caption(reader: &ShardReader, i: usize, shard: &Path) -> anyhow::Result<String> {
    let at = format!("{}#{i}", shard.file_name().unwrap_or_default().to_string_lossy());
    Ok(match reader.any_record(i)? {
        AnyRecord::RigidExample(e) => {
            format!(
                "{} by {}, scale {}, {} contacts, mu {:.2} ({at})",
                e.object_id,
                e.hand,
                e.scale_index,
                e.contact_points.len(),
                e.friction
            )
        }
        AnyRecord::MpmExample(e) => {
            format!("{} push {}, E {:.0}, |F| {:.3} ({at})", e.body_id, e.example_index, e.youngs, norm(&e.force))
        }
        AnyRecord::ClothExample(e) => format!("{} {} ({at})", e.garment_id, e.motion),
        AnyRecord::Object(o) => format!("{} ({at})", o.object_id),
    })
}

fn counted(map: &BTreeMap<String, usize>) -> Vec<(String, f64)> {
    let mut v: Vec<(String, f64)> = map.iter().map(|(k, n)| (k.clone(), *n as f64)).collect();
    v.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    v
}

fn page(m: &RunManifest, run_dir: &Path, shards: &[PathBuf], st: &Stats, gallery: &str) -> String {
    let mut h = head(m, run_dir, shards);
    h += &contents(st);
    h += &run_status(m);
    h += &rigid_labels(st);
    h += &validation(st);
    h += &simulated(st);
    h += "<h2>Gallery</h2><p>Front, side and top views: the object cloud coloured by the contact heatmap (grey 0, yellow to red 1), forces as arrows, the hand (or the deformable's target cloud) in light blue.</p><div class=\"gallery\">";
    h += gallery;
    h += "</div></body></html>\n";
    h
}

/// The page's head, style and the line naming the run.
fn head(m: &RunManifest, run_dir: &Path, shards: &[PathBuf]) -> String {
    let mut h = String::new();
    let _ = write!(
        h,
        r#"<!doctype html><html><head><meta charset="utf-8"><title>contactforge report: {name}</title><style>
body{{font-family:system-ui,sans-serif;margin:24px;max-width:1400px;color:#222}} h2{{margin-top:32px;border-bottom:1px solid #ddd}}
.charts{{display:flex;flex-wrap:wrap;gap:12px}} .chart{{background:#fafafa;border:1px solid #e4e4e4;font-size:11px}}
.chart .title{{font-weight:600;font-size:13px}} .chart .sub{{fill:#666}} table{{border-collapse:collapse}} td,th{{padding:3px 10px;border-bottom:1px solid #eee;text-align:left}}
.gallery{{display:flex;flex-wrap:wrap;gap:12px}} figure{{margin:0;width:480px}} figure img{{width:480px;border:1px solid #ddd}} figcaption{{font-size:12px;color:#444}}
.ok{{color:#197a2c}} .bad{{color:#b3261e}}
</style></head><body><h1>contactforge report: {name}</h1>
<p>Run <code>{dir}</code>, recipe <code>{recipe}</code> (hash {hash}), code {code}, seed {seed}; {n} shards, {state}.</p>"#,
        name = escape(&m.recipe_name),
        dir = escape(&run_dir.display().to_string()),
        recipe = escape(&m.recipe),
        hash = &m.recipe_hash.get(..12).unwrap_or(""),
        code = escape(&m.code_version),
        seed = m.seed,
        n = shards.len(),
        state = if m.complete { "complete" } else { "incomplete (the run is in progress or was stopped)" }
    );
    h
}

/// Records per kind, per hand and per object, and the object sizes.
fn contents(st: &Stats) -> String {
    let mut h = String::new();
    h += "<h2>Contents</h2><div class=\"charts\">";
    let kinds: Vec<(String, f64)> = st.kinds.iter().map(|(k, n)| (k.to_string(), *n as f64)).collect();
    h += &bars("records per kind", &kinds);
    h += &bars("rigid examples per hand", &counted(&st.examples_per_hand));
    let per_object = counted(&st.examples_per_object);
    h += &bars(
        &format!("rigid examples per object ({} objects{})", per_object.len(), if per_object.len() > 30 { ", top 30" } else { "" }),
        &per_object[..per_object.len().min(30)],
    );
    h += &histogram("object sizes (longest edge)", "m", &st.scales, 16, false);
    h += "</div>";

    h
}

/// Items per part by status, and the reasons of the failed ones.
fn run_status(m: &RunManifest) -> String {
    let mut h = String::new();
    h += "<h2>Run status</h2><table><tr><th>part</th><th>total</th><th>done</th><th>failed</th><th>pending</th></tr>";
    let row = |name: &str, statuses: Vec<&str>| {
        let c = |s: &str| statuses.iter().filter(|x| **x == s).count();
        format!(
            "<tr><td>{name}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            statuses.len(),
            c("done"),
            c("failed"),
            c("pending")
        )
    };
    h += &row("objects", m.objects.values().map(|o| o.status.as_str()).collect());
    for (part, jobs) in &m.jobs {
        h += &row(part, jobs.values().map(|o| o.status.as_str()).collect());
    }
    h += "</table>";
    let failures: Vec<String> = m
        .objects
        .iter()
        .filter(|(_, o)| o.status == "failed")
        .map(|(id, o)| format!("<li><b>{}</b> ({}): {}</li>", escape(id), escape(&o.source), escape(o.reason.as_deref().unwrap_or("?"))))
        .chain(m.jobs.values().flatten().filter(|(_, b)| b.status == "failed").map(|(id, b)| {
            format!("<li><b>{}</b> ({}): {}</li>", escape(id), escape(&b.source), escape(b.reason.as_deref().unwrap_or("?")))
        }))
        .collect();
    if !failures.is_empty() {
        h += &format!("<p>Failures:</p><ul>{}</ul>", failures.join(""));
    }

    h
}

/// The rigid labels' force, friction, wrench and motion histograms.
fn rigid_labels(st: &Stats) -> String {
    let mut h = String::new();
    if !st.normal_force.is_empty() {
        h += "<h2>Rigid labels</h2><div class=\"charts\">";
        h += &histogram("contact normal force", "N", &st.normal_force, 20, false);
        h += &histogram("friction-cone use |f_t| / (mu f_n) (at most 1)", "", &st.cone_use, 20, false);
        h += &histogram("friction coefficient mu", "", &st.friction, 14, false);
        h += &histogram("contacts per example", "", &st.contacts_per_example, 6, false);
        h += &histogram("wrench force |F|", "N", &st.wrench_force, 20, true);
        h += &histogram("wrench torque |T|", "N m", &st.wrench_torque, 20, true);
        h += &histogram("largest point motion of the target", "mm", &st.motion_mm, 20, false);
        h += "</div>";
        let outside = st.cone_use.iter().filter(|&&u| u > 1.0 + 1e-6).count();
        let _ = write!(h, "<p>{} of {} contact forces lie inside their friction cone.</p>", st.cone_use.len() - outside, st.cone_use.len());
    }

    h
}

/// Validated and recovered shares per hand, and the failure reasons.
fn validation(st: &Stats) -> String {
    let mut h = String::new();
    h += "<h2>Validation (rigid labels re-derived: force step for the stored wrench, then rapier)</h2>";
    if st.validation.is_empty() {
        h += "<p>No rigid examples to validate.</p>";
    } else {
        // (validated, examples, failure reasons, recovered, recovery tried)
        type Tally<'a> = (usize, usize, BTreeMap<&'a str, usize>, usize, usize);
        let mut per_hand: BTreeMap<&str, Tally> = BTreeMap::new();
        for (hand, ok, why, recovered) in &st.validation {
            let e = per_hand.entry(hand).or_default();
            e.0 += usize::from(*ok);
            e.1 += 1;
            e.3 += usize::from(*recovered == Some(true));
            e.4 += usize::from(recovered.is_some());
            if let Some(why) = why {
                *e.2.entry(why).or_default() += 1;
            }
        }
        let ok: usize = per_hand.values().map(|e| e.0).sum();
        let _ = write!(
            h,
            "<p>{ok} of {} sampled examples validate ({:.1} %){}.</p><div class=\"charts\">",
            st.validation.len(),
            crate::measure::percent(ok, st.validation.len()),
            if st.articulated > 0 {
                format!("; {} of them are on articulated objects, validated and recovered in joint space", st.articulated)
            } else {
                String::new()
            }
        );
        h += &bars(
            "validated per hand (%)",
            &per_hand.iter().map(|(k, e)| (k.to_string(), crate::measure::percent(e.0, e.1))).collect::<Vec<_>>(),
        );
        h += &bars(
            "recovered from the heatmap alone per hand (%)",
            &per_hand.iter().map(|(k, e)| (k.to_string(), crate::measure::percent(e.3, e.4))).collect::<Vec<_>>(),
        );
        h += "</div><p>Validated: the force step at the stored contacts reproduces the stored wrench and rapier moves the object onto the target within 1 mm. Recovered: NMS contacts from the heatmap, palm initialization, refinement from the rest pose, and the same physics check with the refined forces.</p><ul>";
        for (hand, (_, _, reasons, _, _)) in &per_hand {
            for (why, n) in reasons {
                let _ = write!(h, "<li class=\"bad\">{}: {n} failed: {}</li>", escape(hand), escape(why));
            }
        }
        h += "</ul>";
    }

    h
}

/// The deformable and cloth examples' histograms.
fn simulated(st: &Stats) -> String {
    let mut h = String::new();
    if !st.mpm_force.is_empty() {
        h += "<h2>3D deformables (MLS-MPM)</h2><div class=\"charts\">";
        h += &histogram("push force |F|", "N", &st.mpm_force, 16, true);
        h += &histogram("Young's modulus E", "Pa", &st.mpm_youngs, 16, true);
        h += "</div>";
        let _ = write!(h, "<p>{} of {} pushes ended at rest within the horizon.</p>", st.mpm_at_rest.0, st.mpm_at_rest.1);
    }
    if !st.cloth_motions.is_empty() {
        h += "<h2>Cloth</h2><div class=\"charts\">";
        h += &bars("examples per motion", &counted(&st.cloth_motions));
        h += &histogram("stretch stiffness", "", &st.cloth_stretch, 16, true);
        h += "</div>";
        let _ = write!(h, "<p>{} of {} drags and folds ended at rest.</p>", st.cloth_at_rest.0, st.cloth_at_rest.1);
    }

    h
}
