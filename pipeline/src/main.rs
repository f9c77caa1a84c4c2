//! contactforge: staged, resumable generation of contact-synthesis training data.

use clap::{Parser, Subcommand};
use contactforge::bench::{self, cloth as bench_cloth, labels as bench_labels, mpm as bench_mpm, plan, refine as bench_refine};
use contactforge::input::{hands, python};
use contactforge::kinds::coacd_worker as worker;
use contactforge::run;
use contactforge::rundir::layout;
use contactforge::tools::{export, inspect, refine as refine_cmd, report, validate};
use std::path::PathBuf;
use std::process::ExitCode;

/// `--version`: the program's version and the shard schema version it writes.
fn long_version() -> &'static str {
    static TEXT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TEXT.get_or_init(|| format!("{} (shard schema v{})", env!("CARGO_PKG_VERSION"), contactforge_shards::SCHEMA_VERSION))
}

#[derive(Parser)]
#[command(
    name = "contactforge",
    version = long_version(),
    about = "Generate contact-synthesis training data (ManiFoundation-style) as MCAP shards.",
    long_about = "Generate contact-synthesis training data (ManiFoundation-style) as MCAP shards.\n\n\
        A recipe (TOML, see manifests/demo.toml) names the objects and the stage parameters. \
        `run` processes every object (load, remesh watertight, mass properties, convex \
        decomposition, oriented point cloud, and with a [rigid] section rigid grasp labels for \
        every hand in manifests/hands/), caches each stage's output under <out>/cache, records \
        per-object status in <out>/run.json and writes <out>/shards/shard-*.mcap.\n\n\
        Runs are resumable: kill one at any moment and run the same command again; finished \
        work is reused and the shards come out byte-identical. `run --shard i/n` splits a run \
        over n machines (scripts/ray_generate.py drives it on Ray).",
    after_help = "Examples:\n  contactforge run manifests/demo.toml\n  contactforge status runs/demo\n  contactforge inspect runs/demo/shards/shard-00000.mcap --index 3 --png example.png\n  contactforge report runs/demo\n  contactforge plan manifests/manifm-200k.toml --objects 700 --garments 520\n  contactforge hand manifests/hands/leap_hand.toml"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a recipe: process all objects and write shards (resumes a killed run).
    Run {
        /// Recipe file, e.g. manifests/demo.toml.
        recipe: PathBuf,
        /// Run directory (default: the recipe's `output`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Distributed generation: compute only the shards k with k % n == i (i counts from
        /// 0). Workers may share one --out or write to separate ones; either way every shard
        /// is byte-identical to a single-machine run's, and a shard already written is skipped,
        /// so a retried or rerun worker only does what is missing. See the README.
        #[arg(long, value_name = "i/n")]
        shard: Option<layout::Slice>,
    },
    /// Print what a recipe will produce (objects, records, examples, shards) and an estimated
    /// CPU time, timing each stage once on a procedural proxy object. Nothing is written.
    Plan {
        recipe: PathBuf,
        /// Plan for this many objects instead of what the sources match now.
        #[arg(long)]
        objects: Option<usize>,
        /// Plan for this many garment files instead of what `cloth.glob` matches now (the
        /// recipe's procedural garments come on top).
        #[arg(long)]
        garments: Option<usize>,
    },
    /// Summarize a run directory: objects done / failed per stage, failures with reasons.
    Status { run_dir: PathBuf },
    /// Print a shard's summary and one record as text.
    Inspect {
        shard: PathBuf,
        /// Record to print (index within the shard).
        #[arg(long, default_value_t = 0)]
        index: usize,
        /// Print the record as JSON (all values) instead of a summary.
        #[arg(long)]
        json: bool,
        /// With --json: every record of the shard instead, one JSON line each (what the
        /// independent checker compares against).
        #[arg(long, requires = "json")]
        all: bool,
        /// Also draw the record to this PNG: front, side and top views of the cloud coloured
        /// by the contact heatmap, force arrows, the hand's points (or a deformable body's
        /// target cloud) in light blue.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Write a static HTML page about a run: records per kind, hand and object; force, friction
    /// cone, wrench, deformable and cloth distributions; re-validation of a sample of rigid
    /// labels; failures; a gallery of rendered examples. Open <out>/index.html in a browser.
    #[command(after_help = "Example:\n  contactforge report runs/demo && xdg-open runs/demo/report/index.html")]
    Report {
        run_dir: PathBuf,
        /// Folder for index.html and gallery/ (default: <run_dir>/report).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Pictures in the gallery, shared among rigid, deformable and cloth examples.
        #[arg(long, default_value_t = 12)]
        gallery: usize,
        /// Rigid examples to re-validate (evenly spaced over the run; about 10 ms each).
        #[arg(long, default_value_t = 200)]
        validate: usize,
        /// Folders of hand configs (repeatable). Shards carry their hands, so none is needed; a
        /// config found here under a shard hand's name must have the same content, else refused.
        #[arg(long = "hands-dir")]
        hands_dirs: Vec<PathBuf>,
    },
    /// Measure the object stages on a folder of meshes: remesh CPU-s, faces and Hausdorff per
    /// object, CoACD CPU-s, and objects/hour end to end.
    Bench {
        /// Folder of meshes (e.g. ../shared/assets/meshes).
        meshes: PathBuf,
        /// How many meshes go through CoACD and the end-to-end run (CoACD is slow).
        #[arg(long, default_value_t = 3)]
        coacd_objects: usize,
    },
    /// Measure rigid label generation per hand on preprocessed meshes (examples per CPU-second,
    /// acceptance, rejection reasons) and fingertip IK against PyBullet (scripts/bench.sh
    /// installs it).
    BenchLabels {
        /// Folder of meshes (e.g. ../shared/assets/meshes); the first `--objects` .obj files.
        meshes: PathBuf,
        /// Hand configs to measure (repeat the flag).
        #[arg(long = "hand", required = true)]
        hands: Vec<PathBuf>,
        #[arg(long, default_value_t = 4)]
        objects: usize,
        /// Examples wanted per object and scale.
        #[arg(long, default_value_t = 16)]
        examples: usize,
        /// Random joint configurations whose fingertips become IK targets.
        #[arg(long, default_value_t = 500)]
        ik_targets: usize,
    },
    /// Write shards in another dataset layout. `manifm`: ManiFM's rigid pickles (one per object,
    /// scale and hand, their field names) and one pickle per deformable body, so their
    /// training code can read the data. `parquet`: one Parquet dataset per record kind
    /// (`<dir>/<kind>/<shard>.parquet`, a row per record, tensors as list columns with their
    /// dtype and shape in the field metadata) for Hugging Face datasets, Ray Data, DuckDB and
    /// Polars; rerunning it keeps the files already written from the same shards.
    #[command(
        after_help = "Examples:\n  contactforge export --format manifm runs/demo/shards/*.mcap exports/demo\n  contactforge export --format parquet runs/demo/shards/*.mcap exports/demo-parquet\n  duckdb -c \"SELECT hand, count(*), avg(friction) FROM 'exports/demo-parquet/rigid_example/*.parquet' GROUP BY hand\""
    )]
    Export {
        /// Shard files (e.g. runs/demo/shards/*.mcap), then the output folder.
        #[arg(required = true, num_args = 2..)]
        paths: Vec<PathBuf>,
        /// manifm or parquet.
        #[arg(long, default_value = "manifm")]
        format: String,
    },
    /// MLS-MPM speed: particle-steps per CPU-second on a 10k-particle plastic cube on a 64^3
    /// grid, next to the same scene in Taichi's CPU backend (scripts/bench.sh mpm installs it).
    BenchMpm {
        /// Measured steps (after 50 warm-up steps); 0 measures the labelled examples only.
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        /// Also measure with this many threads.
        #[arg(long, default_value_t = 2)]
        threads: usize,
    },
    /// Cloth speed: milliseconds per step and vertex-iterations per CPU-second for a T-shirt of
    /// about 1.5k vertices and a 3.5k-vertex garment with self-collision (DiffCloth: 164 ms per
    /// step on a 1.4k-vertex shirt), and CPU-seconds per labelled drag or fold.
    BenchCloth {
        /// Folder with tshirt.obj and dress.obj (default: ../shared/assets/garments when present,
        /// else procedural outlines of the same sizes).
        #[arg(long)]
        garments: Option<PathBuf>,
        /// Measured steps per garment (a drop from 0.5 du onto the ground).
        #[arg(long, default_value_t = 200)]
        steps: usize,
        /// Garment files (in --garments) whose drags and folds are labelled, decimated to 1.5k
        /// vertices; a missing file falls back to the procedural T-shirt.
        #[arg(long, value_delimiter = ',', default_value = "tshirt.obj")]
        label_garments: Vec<String>,
        /// Labelled examples per garment and setting.
        #[arg(long, default_value_t = contactforge::bench::cloth_labels::EXAMPLES)]
        examples: usize,
        /// Skip the convergence check and its sensitivity floor (together about 11x the defaults).
        #[arg(long)]
        no_convergence: bool,
    },
    /// Re-derive every stored rigid label: is it achievable (the friction-cone force step for its
    /// wrench at its contacts, then a physics check in rapier), and can it be recovered from its
    /// heatmap alone (NMS contacts, the hand seated on them, refinement, the same physics)?
    /// Prints success per hand with failure reasons and timings; writes a JSON report.
    Validate {
        /// Shard files (e.g. runs/demo/shards/*.mcap).
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Folders of hand configs (repeatable). Shards carry their hands, so none is needed; a
        /// config found here under a shard hand's name must have the same content, else refused.
        #[arg(long = "hands-dir")]
        hands_dirs: Vec<PathBuf>,
        /// Write the full report (every example) here as JSON.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Write each label not recovered from its heatmap into this folder as the input of
        /// `contactforge refine` (<shard>-<record>-<hand>.json: cloud, normals, heatmap, wrench
        /// or joint, friction, mesh), to re-run one by one with that hand's config.
        #[arg(long)]
        failures: Option<PathBuf>,
    },
    /// Refine one input given as a JSON file ({points, normals, heatmap, wrench? or joint?,
    /// friction?, mesh?}): NMS contacts, palm initialization, friction-cone forces for the
    /// wrench (none: force closure; joint {projection, effort}: an articulated object's
    /// generalized force); with the object's mesh {vertices, faces}, the iterative refinement
    /// of palm pose, joints and forces.
    Refine {
        input: PathBuf,
        /// Hand config (manifests/hands/*.toml).
        #[arg(long)]
        hand: PathBuf,
    },
    /// Refinement on the paper's Table II protocol with our own ground-truth grasps: success
    /// rates (task-oriented and force closure) and milliseconds per refinement, per hand; then
    /// recovery from each label's heatmap alone, clean and degraded (blurred, binarised,
    /// shifted 5 / 10 mm, a spurious blob); the same for articulated labels in joint space.
    BenchRefine {
        meshes: PathBuf,
        #[arg(long = "hand", required = true)]
        hands: Vec<PathBuf>,
        #[arg(long, default_value_t = 3)]
        objects: usize,
        #[arg(long, default_value_t = 4)]
        examples: usize,
        /// Built-in articulated objects (lidded box, drawer, door, in turn) measured in joint
        /// space after the meshes; 0: none.
        #[arg(long, default_value_t = 3)]
        articulated: usize,
        /// Print every failed refinement: mode, contacts, residual, fingertip distance,
        /// iterations, penetration, and how far each contact ended from its goal.
        #[arg(long)]
        list_failures: bool,
    },
    /// Load a hand config (manifests/hands/*.toml) and print its model: joints, limits, rest
    /// pose, fingertips, finger groups, collision geometry.
    Hand { config: PathBuf },
    /// Internal: convex decomposition worker (mesh JSON on stdin, pieces JSON on stdout).
    #[command(name = "__decompose", hide = true)]
    Decompose { library: PathBuf, params: String },
}

fn main() -> ExitCode {
    // Behave like other command-line tools when piped into `head`: end quietly.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    python::init();
    let result = match cli.command {
        Command::Run { recipe, out, threads, shard } => {
            let slice = shard.unwrap_or(layout::Slice::WHOLE);
            run::run(&recipe, &run::RunOptions { out, threads, slice }).map(|s| {
                let whose = if slice.is_whole() { String::new() } else { format!(" (shard slice {slice}, {} already written)", s.skipped) };
                println!(
                    "{} objects done, {} failed; {} records in {} shards under {}{whose}",
                    s.ok,
                    s.failed,
                    s.records,
                    s.shards,
                    s.run_dir.join("shards").display()
                );
            })
        }
        Command::Plan { recipe, objects, garments } => plan::plan(&recipe, objects, garments),
        Command::Status { run_dir } => inspect::status(&run_dir),
        Command::Inspect { shard, all: true, .. } => inspect::json_lines(&shard),
        Command::Inspect { shard, index, json, png, all: false } => inspect::inspect(&shard, index, json).and_then(|()| match png {
            Some(path) => inspect::picture(&shard, index, &path),
            None => Ok(()),
        }),
        Command::Report { run_dir, out, gallery, validate, hands_dirs } => {
            report::report(&report::ReportOptions { run_dir, out, gallery, validate, hands_dirs })
        }
        Command::Bench { meshes, coacd_objects } => bench::objects::bench(&meshes, coacd_objects),
        Command::BenchLabels { meshes, hands, objects, examples, ik_targets } => {
            bench_labels::bench_labels(&bench_labels::BenchLabels { meshes, objects, hands, examples, ik_targets })
        }
        Command::Export { mut paths, format } => {
            let out = paths.pop().expect("clap requires two paths");
            export::export(&paths, &format, &out)
        }
        Command::BenchCloth { garments, steps, label_garments, examples, no_convergence } => {
            bench_cloth::bench_cloth(&bench_cloth::BenchCloth { garments, steps, label_garments, examples, convergence: !no_convergence })
        }
        Command::BenchMpm { steps, threads } => bench_mpm::bench_mpm(&bench_mpm::BenchMpm { steps, threads }),
        Command::Validate { shards, hands_dirs, report, failures } => {
            validate::validate(&shards, &hands_dirs, report.as_deref(), failures.as_deref())
        }
        Command::Refine { input, hand } => refine_cmd::refine(&input, &hand),
        Command::BenchRefine { meshes, hands, objects, articulated, examples, list_failures } => {
            bench_refine::bench_refine(&meshes, &hands, objects, articulated, examples, list_failures)
        }
        Command::Hand { config } => hands::describe(&config),
        Command::Decompose { library, params } => worker::serve(&library, &params),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
