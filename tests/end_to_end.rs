//! End-to-end tests: run the real `contactforge` binary on recipes written into temporary
//! directories, then check the shards independently with tests/check_shards.py (Foxglove's
//! `mcap` package, trimesh, manifold3d).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_contactforge")
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn python() -> PathBuf {
    repo().join(".venv/bin/python")
}

fn scratch(name: &str) -> PathBuf {
    let dir = repo().join("target").join("e2e").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn run(args: &[&str]) -> Output {
    Command::new(exe()).args(args).output().expect("contactforge starts")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn manifest(run_dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(run_dir.join("run.json")).unwrap()).unwrap()
}

/// Every record as `contactforge inspect --json` prints it, one JSON object per line.
fn rust_dump(run_dir: &Path, into: &Path) {
    let m = manifest(run_dir);
    let mut lines = String::new();
    for shard in m["shards"].as_array().unwrap() {
        let file = shard["file"].as_str().unwrap();
        // One process per shard: every record as a JSON line with its index.
        let o = run(&["inspect", run_dir.join(file).to_str().unwrap(), "--json", "--all"]);
        assert!(o.status.success(), "{}", text(&o));
        let mut count = 0;
        for line in String::from_utf8(o.stdout).unwrap().lines() {
            let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
            v["shard"] = Path::new(file).file_name().unwrap().to_str().unwrap().into();
            lines.push_str(&serde_json::to_string(&v).unwrap());
            lines.push('\n');
            count += 1;
        }
        assert_eq!(count, shard["records"].as_u64().unwrap(), "{file}: inspect --all printed another record count");
    }
    std::fs::write(into, lines).unwrap();
}

fn check_shards(run_dir: &Path, extra: &[&str]) {
    let dump = run_dir.join("rust-dump.jsonl");
    rust_dump(run_dir, &dump);
    let o = Command::new(python())
        .arg(repo().join("tests/check_shards.py"))
        .arg(run_dir.join("shards"))
        .arg("--rust-dump")
        .arg(&dump)
        .args(extra)
        .output()
        .expect("python runs");
    let t = text(&o);
    println!("{t}");
    assert!(o.status.success(), "shard checks failed:\n{t}");
}

fn shard_bytes(run_dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(run_dir.join("shards"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    v.sort();
    v
}

/// Like the demo, smaller: procedural objects, the built-in hand, light CoACD settings.
fn demo_like() -> String {
    format!(
        r#"
name = "e2e"
seed = 11
shard_size = 8
[[sources]]
procedural = {{ count = 8 }}
[[sources]]
articulated = {{ count = 3 }}
[scales]
count = 2
[decompose.coacd]
threshold = 0.1
preprocess_resolution = 30
mcts_iterations = 60
mcts_nodes = 10
[rigid]
hands = ["{}"]
[rigid.params]
examples = 3
[mpm]
objects = 1
ropes = 1
[mpm.params]
particles = 1500
examples = 2
materials = 1
horizon = 0.1
settle_time = 0.05
[cloth]
outlines = ["tshirt"]
spacing = 1.0
[cloth.params]
examples = 2
materials = 1
points = 256
settle_time = 3.0
release_time = 0.3
"#,
        repo().join("manifests/hands/forge_hand.toml").display()
    )
}

#[test]
fn kill_nine_resume_and_thread_count_give_identical_shards() {
    let dir = scratch("resume");
    std::fs::write(dir.join("recipe.toml"), demo_like()).unwrap();
    let recipe = dir.join("recipe.toml");
    let (a, b) = (dir.join("a"), dir.join("b"));

    // Uninterrupted, one thread.
    let o = run(&["run", recipe.to_str().unwrap(), "--out", a.to_str().unwrap(), "--threads", "1"]);
    assert!(o.status.success(), "{}", text(&o));

    // Two threads, killed with SIGKILL once some objects are finished.
    let mut child = Command::new(exe())
        .args(["run", recipe.to_str().unwrap(), "--out", b.to_str().unwrap(), "--threads", "2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        // Finished objects are logged one line each while the run goes on.
        let done = std::fs::read_to_string(b.join("objects.jsonl"))
            .map(|log| log.lines().filter(|l| l.contains("\"status\":\"done\"")).count())
            .unwrap_or(0);
        if done >= 2 {
            break;
        }
        assert!(child.try_wait().unwrap().is_none(), "run finished before it could be killed");
        assert!(start.elapsed() < Duration::from_secs(300), "no object finished in time");
        std::thread::sleep(Duration::from_millis(20));
    }
    // A second run on the same directory must refuse while the first holds it.
    let second = run(&["run", recipe.to_str().unwrap(), "--out", b.to_str().unwrap()]);
    assert!(!second.status.success());
    assert!(text(&second).contains("another contactforge run"), "{}", text(&second));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let killed = manifest(&b);
    assert_eq!(killed["complete"], false, "the kill came after the run completed");
    // `status` on the killed run shows the objects it finished.
    let st = run(&["status", b.to_str().unwrap()]);
    assert!(st.status.success() && text(&st).contains("incomplete"), "{}", text(&st));
    assert!(!text(&st).contains(" 0 done"), "{}", text(&st));

    let o = run(&["run", recipe.to_str().unwrap(), "--out", b.to_str().unwrap(), "--threads", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let resumed = manifest(&b);
    let reused = resumed["objects"].as_object().unwrap().values().filter(|o| o["stages"]["prepare"]["status"] == "cached").count();
    assert!(reused >= 2, "finished objects were not reused ({reused})");
    let (sa, sb) = (shard_bytes(&a), shard_bytes(&b));
    assert!(!sa.is_empty());
    assert_eq!(sa.len(), sb.len());
    for ((na, ba), (nb, bb)) in sa.iter().zip(&sb) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na} differs between the uninterrupted 1-thread run and the killed 2-thread run");
    }
    check_shards(&a, &["--pieces", "--normals", "--examples", "--hands", "forge_hand", "--articulated", "--mpm", "--cloth"]);

    // The rigid labels re-validate: force step for their wrench, then rapier reaches the target.
    let shards: Vec<String> = sa.iter().map(|(n, _)| a.join("shards").join(n).to_string_lossy().into_owned()).collect();
    let mut args = vec!["validate", "--hands-dir"];
    let hands_dir = repo().join("manifests/hands");
    args.push(hands_dir.to_str().unwrap());
    args.extend(shards.iter().map(String::as_str));
    let v = run(&args);
    assert!(v.status.success(), "{}", text(&v));
    let line = text(&v).lines().next().unwrap_or_default().to_string();
    let nums: Vec<f64> = line.split(|c: char| !(c.is_ascii_digit() || c == '.')).filter_map(|t| t.parse().ok()).collect();
    assert!(nums.len() >= 3 && nums[0] >= 0.95 * nums[1], "fewer than 95 % of the rigid labels validate: {line}");

    // A new cloud stage (its version bumped) recomputes the clouds and the labels that read
    // them, and reuses every remesh and CoACD result (the shards are removed so that their
    // work is redone; the code is the same, so they come back byte for byte).
    std::fs::remove_dir_all(a.join("shards")).unwrap();
    let o = Command::new(exe())
        .args(["run", recipe.to_str().unwrap(), "--out", a.to_str().unwrap(), "--threads", "2"])
        .env("CONTACTFORGE_BUMP_STAGE", "cloud")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let bumped = manifest(&a);
    for (id, obj) in bumped["objects"].as_object().unwrap() {
        let st = |stage: &str| obj["stages"][stage]["status"].as_str().unwrap_or("-").to_string();
        assert_eq!((st("prepare"), st("decompose")), ("cached".into(), "cached".into()), "{id}: remesh or CoACD redone");
        assert_eq!(st("cloud"), "done", "{id}: cloud not recomputed");
        assert_eq!(st("labels"), "done", "{id}: labels not recomputed after their cloud changed");
    }
    assert!(shard_bytes(&a) == sa, "shards differ after recomputing the clouds with the same code");
}

/// The shared meshes are remeshed once for both checks: every object watertight and faithful
/// to its source, and the four hands' labels on all of them.
#[test]
fn shared_meshes_remesh_faithfully_and_four_hands_label_them_at_four_sizes_passing_the_independent_check() {
    let assets = repo().join("../shared/assets");
    if !assets.join("hands").exists() {
        eprintln!("skipped: ../shared/assets is not present");
        return;
    }
    let dir = scratch("hands");
    let m = assets.join("meshes").canonicalize().unwrap();
    let names = ["leap_hand", "panda_gripper", "kinova_3f", "forge_hand"];
    let hands: Vec<String> = names.iter().map(|h| format!("\"{}\"", repo().join(format!("manifests/hands/{h}.toml")).display())).collect();
    // Every shared mesh (the open, multi-piece and soup ones included), at the default four
    // sizes in 0.05-0.4 m.
    let recipe = format!(
        "name = \"hands\"\nseed = 5\nshard_size = 64\n[[sources]]\nglob = \"{0}/*.obj\"\n[[sources]]\nglob = \"{0}/*.[sS][tT][lL]\"\n\
         [scales]\ncount = 4\n[decompose]\nenabled = false\n[rigid]\nhands = [{1}]\n[rigid.params]\nexamples = 1\n",
        m.display(),
        hands.join(", ")
    );
    std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let st = run(&["status", out.to_str().unwrap()]);
    for h in names {
        assert!(text(&st).contains(&format!("labels {h}:")), "{}", text(&st));
    }
    // Each hand labels nearly every mesh.
    let man = manifest(&out);
    let objects = man["objects"].as_object().unwrap();
    assert_eq!(objects.len(), 24);
    for (id, obj) in objects {
        assert_eq!(obj["status"], "done", "{id}: {obj}");
    }
    for h in names {
        let labelled = objects.values().filter(|o| o["labels"][h]["accepted"].as_u64().unwrap_or(0) > 0).count();
        println!("{h}: examples on {labelled} of 24 meshes");
        // A parallel gripper opening 8 cm cannot hold many meshes at 0.2-0.4 m.
        let least = if h == "panda_gripper" { 16 } else { 20 };
        assert!(labelled >= least, "{h} produced examples on only {labelled} of 24 meshes");
    }
    // The independent check re-derives every label's hand geometry from the shard alone:
    // every label passes.
    // The object records are checked against their sources (watertight, Hausdorff, volume,
    // normals) in the same pass.
    let sources = m.join("manifest.json");
    check_shards(&out, &["--examples", "--hands", &names.join(","), "--source-manifest", sources.to_str().unwrap(), "--normals"]);
    // So does validate, with no hand config at hand.
    let shards: Vec<String> =
        std::fs::read_dir(out.join("shards")).unwrap().map(|e| e.unwrap().path().to_string_lossy().into_owned()).collect();
    let mut args = vec!["validate"];
    args.extend(shards.iter().map(String::as_str));
    let v = run(&args);
    assert!(v.status.success() && text(&v).contains("validated"), "{}", text(&v));
}

/// A hand no config in `manifests/hands` describes (the shared Robotiq 3-finger URDF, with a
/// config written here: 10 variables, the two side fingers' spread coupled) labels two scanned
/// meshes (the Stanford bunny and a photogrammetry bottle) at four sizes, and `validate`
/// recovers at least 90 % of those labels from their heatmap alone.
#[test]
fn a_hand_configured_in_the_test_recovers_its_labels_from_their_heatmaps_on_scanned_meshes() {
    let assets = repo().join("../shared/assets");
    if !assets.join("hands/robotiq_3finger").exists() {
        eprintln!("skipped: ../shared/assets is not present");
        return;
    }
    let dir = scratch("new-hand");
    let urdf = assets.join("hands/robotiq_3finger/urdf/robotiq_3finger_description.urdf").canonicalize().unwrap();
    let mut config = format!(
        "name = \"robotiq_3f\"\nurdf = \"{}\"\npalm_link = \"gripper_palm\"\napproach = [0.0, 0.0, 1.0]\nbackoff = [0.08, 0.16]\n\
         fingertips = [\n  {{ link = \"fingerA_tip\", radius = 0.01 }},\n  {{ link = \"fingerB_tip\", radius = 0.01 }},\n  {{ link = \"fingerC_tip\", radius = 0.01 }},\n]\n\
         couplings = [ {{ joint = \"gripper_fingerC_knuckle\", follows = \"gripper_fingerB_knuckle\" }} ]\n[rest]\ngripper_fingerB_knuckle = 0.0\n",
        urdf.display()
    );
    for finger in ["A", "B", "C"] {
        for (joint, value) in [(2, 0.5), (3, 0.0), (4, 0.0)] {
            config.push_str(&format!("gripper_finger{finger}_joint_{joint} = {value}\n"));
        }
    }
    std::fs::write(dir.join("robotiq_3f.toml"), config).unwrap();
    let m = assets.join("meshes").canonicalize().unwrap();
    let recipe = format!(
        "name = \"new-hand\"\nseed = 3\nshard_size = 64\n[[sources]]\nglob = \"{0}/pybullet_bunny.obj\"\n[[sources]]\nglob = \"{0}/trimesh_fuze.obj\"\n\
         [scales]\ncount = 4\n[decompose]\nenabled = false\n[rigid]\nhands = [\"{1}\"]\n[rigid.params]\nexamples = 6\n",
        m.display(),
        dir.join("robotiq_3f.toml").display()
    );
    std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let report_path = dir.join("validation.json");
    let man = manifest(&out);
    let mut args = vec!["validate".to_string(), "--report".into(), report_path.to_string_lossy().into_owned()];
    args.extend(man["shards"].as_array().unwrap().iter().map(|s| out.join(s["file"].as_str().unwrap()).to_string_lossy().into_owned()));
    let v = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(v.status.success(), "{}", text(&v));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(&report_path).unwrap()).unwrap();
    let examples = report["per_hand"]["robotiq_3f"]["examples"].as_u64().unwrap();
    let recovered = report["per_hand"]["robotiq_3f"]["recovered"].as_u64().unwrap();
    assert!(examples >= 24, "only {examples} labels on two meshes at four sizes:\n{}", text(&v));
    assert!(recovered * 10 >= examples * 9, "recovered {recovered} of {examples} from their heatmaps (want >= 90 %):\n{}", text(&v));
}

#[test]
fn broken_hand_files_are_named() {
    let dir = scratch("broken-hand");
    let urdf = std::fs::read_to_string(repo().join("manifests/hands/forge_hand.urdf")).unwrap();
    let spec = std::fs::read_to_string(repo().join("manifests/hands/forge_hand.toml")).unwrap();
    // A link whose collision mesh file does not exist.
    let missing = urdf.replacen(
        "<collision><geometry><sphere radius=\"0.009\"/></geometry></collision>",
        "<collision><geometry><mesh filename=\"package://forge/meshes/tip.stl\"/></geometry></collision>",
        1,
    );
    std::fs::write(dir.join("forge_hand.urdf"), missing).unwrap();
    std::fs::write(dir.join("hand.toml"), &spec).unwrap();
    // A config with an unknown key.
    std::fs::write(dir.join("typo.toml"), spec.replacen("palm_link", "palm_lnk", 1)).unwrap();
    // The same hand with the mesh present (package:// resolves next to the URDF; the scale
    // attribute applies): it loads and labels.
    std::fs::create_dir_all(dir.join("ok/meshes")).unwrap();
    let cube = "v -1 -1 -1\nv 1 -1 -1\nv -1 1 -1\nv 1 1 -1\nv -1 -1 1\nv 1 -1 1\nv -1 1 1\nv 1 1 1\n\
                f 1 3 2\nf 2 3 4\nf 5 6 7\nf 6 8 7\nf 1 2 5\nf 2 6 5\nf 3 7 4\nf 4 7 8\nf 1 5 3\nf 3 5 7\nf 2 4 6\nf 4 8 6\n";
    std::fs::write(dir.join("ok/meshes/tip.obj"), cube).unwrap();
    let present = urdf.replacen(
        "<collision><geometry><sphere radius=\"0.009\"/></geometry></collision>",
        "<collision><geometry><mesh filename=\"package://forge/meshes/tip.obj\" scale=\"0.006 0.006 0.006\"/></geometry></collision>",
        1,
    );
    std::fs::write(dir.join("ok/forge_hand.urdf"), present).unwrap();
    std::fs::write(dir.join("ok/hand.toml"), &spec).unwrap();
    let shown = run(&["hand", dir.join("ok/hand.toml").to_str().unwrap()]);
    assert!(shown.status.success(), "{}", text(&shown));
    assert!(text(&shown).contains("6 actuated variables"), "{}", text(&shown));

    for (config, expect) in [("hand.toml", vec!["tip.stl", "finger_a_tip", "not found"]), ("typo.toml", vec!["typo.toml", "palm_lnk"])] {
        let recipe = format!(
            "name = \"x\"\n[[sources]]\nprocedural = {{ count = 1 }}\n[decompose]\nenabled = false\n[rigid]\nhands = [\"{}\"]\n",
            dir.join(config).display()
        );
        std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
        let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", dir.join("run").to_str().unwrap()]);
        assert!(!o.status.success(), "a broken hand must stop the run before any work");
        for e in expect {
            assert!(text(&o).contains(e), "message does not name {e:?}: {}", text(&o));
        }
    }
}

/// A UV sphere with `2 * n * 2n` triangles, as binary STL.
fn write_big_sphere_stl(path: &Path, n: usize) {
    let (nu, nv) = (n, 2 * n);
    let p = |i: usize, j: usize| {
        let th = std::f32::consts::PI * i as f32 / nu as f32;
        let ph = 2.0 * std::f32::consts::PI * (j % nv) as f32 / nv as f32;
        [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()]
    };
    let mut tris = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            let (a, b, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
            if i != nu - 1 {
                tris.push([a, b, c]);
            }
            if i != 0 {
                tris.push([a, c, d]);
            }
        }
    }
    let mut bytes = vec![0u8; 80];
    bytes.extend((tris.len() as u32).to_le_bytes());
    for t in &tris {
        bytes.extend([0u8; 12]);
        for v in t {
            for c in v {
                bytes.extend(c.to_le_bytes());
            }
        }
        bytes.extend([0u8; 2]);
    }
    std::fs::write(path, bytes).unwrap();
}

/// An inverted T extruded along x in the unit box: a block 0.3 thick with a fin 0.01 thick
/// carrying about 30 % of the surface. Each cap is a fan from a point that sees the whole
/// profile.
fn block_with_fin_obj() -> String {
    let profile = [(-0.5, -0.5), (0.5, -0.5), (0.5, -0.2), (0.005, -0.2), (0.005, 0.5), (-0.005, 0.5), (-0.005, -0.2), (-0.5, -0.2)];
    let mut obj = String::new();
    for x in [-0.5, 0.5] {
        for (y, z) in profile.iter().chain([&(0.0, -0.35)]) {
            obj += &format!("v {x} {y} {z}\n");
        }
    }
    // 1-based: the near cap's profile is 1..=8 and its centre 9; the far cap's 10..=17 and 18.
    for i in 0..8 {
        let j = (i + 1) % 8;
        let (a, b, c, d) = (1 + i, 1 + j, 10 + i, 10 + j);
        obj += &format!("f 9 {b} {a}\nf 18 {c} {d}\nf {a} {d} {c}\nf {a} {b} {d}\n");
    }
    obj
}

#[test]
fn bad_inputs_get_one_clear_line_and_the_run_goes_on() {
    let dir = scratch("bad");
    let inp = dir.join("in");
    std::fs::create_dir_all(&inp).unwrap();
    std::fs::write(inp.join("empty.obj"), "").unwrap();
    std::fs::write(inp.join("garbage.stl"), (0..4000u32).map(|i| ((i * 2654435761u32) >> 13) as u8).collect::<Vec<_>>()).unwrap();
    std::fs::write(inp.join("nan.obj"), "v 0 0 0\nv 1 0 0\nv 0 nan 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n").unwrap();
    std::fs::write(inp.join("zero_area.obj"), "v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n").unwrap();
    std::fs::write(inp.join("flat.obj"), "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n").unwrap();
    std::fs::write(inp.join("points.xyz"), "0 0 0\n").unwrap();
    // Hostile files whose parser errors are internal exceptions: each gets a sentence instead.
    let mut short_stl = vec![0u8; 80];
    short_stl.extend(100u32.to_le_bytes());
    short_stl.extend(vec![0u8; 50 * 10]);
    std::fs::write(inp.join("short.stl"), short_stl).unwrap();
    std::fs::write(inp.join("header.ply"), "ply\nformat ascii 1.0\nelement vertex many\nproperty float x\nend_header\n0 0 0\n").unwrap();
    std::fs::write(inp.join("noformat.ply"), "ply\nelement vertex 3\nproperty float x\nend_header\n0\n1\n2\n").unwrap();
    std::fs::write(inp.join("index.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 9\n").unwrap();
    std::fs::write(inp.join("counts.off"), "OFF\n8 12 0\n0 0 0\n1 0 0\n").unwrap();
    std::fs::write(inp.join("noise.glb"), b"not a binary gltf at all".repeat(10)).unwrap();
    // A closed cube whose only fault is that every other face is wound the wrong way.
    let mut cube = String::new();
    for i in 0..8 {
        cube += &format!("v {} {} {}\n", i & 1, (i >> 1) & 1, (i >> 2) & 1);
    }
    let faces = [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    for (k, f) in faces.iter().enumerate() {
        let f = if k % 2 == 1 { [f[0], f[2], f[1]] } else { *f };
        cube += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    std::fs::write(inp.join("flipped.obj"), cube).unwrap();
    // A plate 0.75 mm thick at the smallest size: too thin for the 1 mm inward step.
    let mut plate = String::new();
    for i in 0..8 {
        plate += &format!("v {} {} {}\n", i & 1, (i >> 1) & 1, 0.015 * ((i >> 2) & 1) as f64);
    }
    for f in faces {
        plate += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    std::fs::write(inp.join("plate.obj"), plate).unwrap();
    // A block with a fin half a millimetre thick at the smallest size: the fin keeps points,
    // marked as too thin for the step (the checker covers the surface and tests the rest).
    std::fs::write(inp.join("fin.obj"), block_with_fin_obj()).unwrap();
    write_big_sphere_stl(&inp.join("million.stl"), 500); // 2 * 500 * 1000 - 2 * 1000 = 998 k faces
                                                         // Garments: a non-manifold one (three triangles on one edge) fails with its reason, the
                                                         // procedural one is labelled.
    std::fs::create_dir_all(dir.join("garments")).unwrap();
    std::fs::write(dir.join("garments/book.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nv 0 -1 0\nf 1 2 3\nf 2 1 4\nf 1 2 5\n").unwrap();
    let recipe = "name = \"bad\"\n[[sources]]\nglob = \"in/*\"\n[[sources]]\nfiles = [\"in/missing.obj\"]\n[[sources]]\nprocedural = { count = 1 }\n[scales]\nvalues = [0.05, 0.2]\n[decompose]\nenabled = false\n[cloth]\nfiles = [\"garments/book.obj\"]\noutlines = [\"rectangle\"]\nspacing = 1.2\n[cloth.params]\nexamples = 1\nmaterials = 1\npoints = 128\nsettle_time = 1.5\nrelease_time = 0.2\n";
    std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let console = text(&o);
    assert!(o.status.success(), "a run with good objects must succeed:\n{console}");
    let m = manifest(&out);
    let objects = m["objects"].as_object().unwrap();
    let expect = [
        ("empty_obj", "file is empty"),
        ("garbage_stl", "not an STL file"),
        ("short_stl", "truncated binary STL"),
        ("header_ply", "bad PLY header at line 3"),
        ("noformat_ply", "bad PLY header"),
        ("index_obj", "refers to vertex"),
        ("counts_off", "truncated OFF"),
        ("noise_glb", "not a GLB file"),
        ("nan_obj", "non-finite"),
        ("zero_area_obj", "zero area"),
        ("flat_obj", "flat"),
        ("points_xyz", "unsupported file extension"),
        ("missing_obj", "not found"),
    ];
    for (id, why) in expect {
        let o = &objects[id];
        assert_eq!(o["status"], "failed", "{id}: {o}");
        let reason = o["reason"].as_str().unwrap();
        assert!(reason.contains(why), "{id}: reason {reason:?} should mention {why:?}");
        assert!(!reason.contains('\n'), "{id}: reason spans lines");
        let file = o["source"].as_str().unwrap();
        let lines: Vec<_> = console.lines().filter(|l| l.starts_with("FAILED") && l.contains(file)).collect();
        assert_eq!(lines.len(), 1, "{id}: expected one console line naming {file}:\n{console}");
        // A reason, not a parser's exception: no class name on the console line.
        let class = lines[0].split(|c: char| !c.is_alphanumeric()).find(|w| w.ends_with("Error") || w.ends_with("Exception"));
        assert!(class.is_none(), "{id}: exception name {class:?} on the console line {:?}", lines[0]);
    }
    // Re-oriented and kept exactly (a rebuild would inflate it by its offset).
    let flipped = &objects["flipped_obj"];
    assert_eq!(flipped["status"], "done", "{flipped}");
    assert!(flipped["notes"].to_string().contains("6 faces wound the wrong way"), "{flipped}");
    // Kept, and said to be too thin for the inward step, in its notes and by `status`.
    let plate = &objects["plate_obj"];
    assert_eq!(plate["status"], "done", "{plate}");
    assert!(plate["notes"].to_string().contains("too thin for the 1.0 mm inward step"), "{plate}");
    let fin = &objects["fin_obj"];
    assert_eq!(fin["status"], "done", "{fin}");
    assert!(fin["notes"].to_string().contains("marked in thin_points"), "{fin}");
    let st = run(&["status", out.to_str().unwrap()]);
    assert!(text(&st).contains("too thin for the inward step") && text(&st).contains("plate_obj"), "{}", text(&st));
    assert!(text(&st).contains("fin_obj"), "{}", text(&st));
    // Independently: unmarked points' steps hold, marked ones are flagged as the schema says,
    // and no part of any surface (the fin's included) is far from a cloud point.
    check_shards(&out, &["--normals"]);
    let big = &objects["million_stl"];
    assert_eq!(big["status"], "done", "{big}");
    assert!(big["notes"].to_string().contains("simplified"), "{big}");
    assert_eq!(objects["s2-box-000"]["status"], "done");
    let cloth = m["cloth"].as_object().unwrap();
    let book = &cloth["cloth-book"];
    assert_eq!(book["status"], "failed", "{book}");
    let reason = book["reason"].as_str().unwrap();
    assert!(reason.contains("book.obj") && reason.contains("non-manifold"), "garment reason {reason:?}");
    assert_eq!(console.lines().filter(|l| l.starts_with("FAILED") && l.contains("book.obj")).count(), 1, "{console}");
    assert_eq!(cloth["cloth-rectangle-000"]["status"], "done", "{}", cloth["cloth-rectangle-000"]);

    // A run where every object fails exits non-zero and says so.
    std::fs::write(dir.join("all_bad.toml"), "name = \"allbad\"\n[[sources]]\nfiles = [\"in/empty.obj\", \"in/nan.obj\"]\n").unwrap();
    let o = run(&["run", dir.join("all_bad.toml").to_str().unwrap(), "--out", dir.join("run2").to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(text(&o).contains("all 2 objects failed"), "{}", text(&o));
}

#[test]
fn recipe_errors_name_the_key() {
    let dir = scratch("recipe");
    std::fs::write(dir.join("r.toml"), "name = \"x\"\n[[sources]]\nprocedural = { count = 1 }\n[cloud]\npoints = 2048\nregion = 3\n")
        .unwrap();
    let o = run(&["run", dir.join("r.toml").to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("cloud") && t.contains("region") && t.contains("r.toml"), "{t}");
}

#[test]
fn urdf_articulated_objects_get_joint_space_labels() {
    let dir = scratch("urdf-objects");
    let data = repo().join("tests/data");
    // Two moving joints: refused with a reason, the rest of the run goes on.
    let door = std::fs::read_to_string(data.join("door.urdf")).unwrap();
    let twice = door.replacen(
        "</robot>",
        "<link name=\"flap\"><collision><geometry><box size=\"0.05 0.02 0.05\"/></geometry></collision></link>\
         <joint name=\"flap_hinge\" type=\"revolute\"><parent link=\"slab\"/><child link=\"flap\"/><origin xyz=\"0.3 0 0\"/>\
         <axis xyz=\"0 0 1\"/><limit lower=\"0\" upper=\"1\" effort=\"1\" velocity=\"1\"/></joint></robot>",
        1,
    );
    std::fs::write(dir.join("two_joints.urdf"), twice).unwrap();
    let recipe = format!(
        "name = \"urdf\"\nseed = 2\n[[sources]]\nurdf = [\"{0}/door.urdf\", \"{0}/drawer.urdf\", \"{1}/two_joints.urdf\"]\n[scales]\nvalues = [0.15, 0.3]\n\
         [decompose]\nenabled = false\n[rigid]\nhands = [\"{2}\"]\n[rigid.params]\nexamples = 4\n",
        data.display(),
        dir.display(),
        repo().join("manifests/hands/forge_hand.toml").display()
    );
    std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("two_joints.urdf") && text(&o).contains("exactly one moving joint"), "{}", text(&o));
    let man = manifest(&out);
    assert_eq!(man["objects"]["door_urdf"]["status"], "done");
    assert_eq!(man["objects"]["drawer_urdf"]["status"], "done");
    check_shards(&out, &["--examples", "--articulated", "--hands", "forge_hand"]);
    // Every joint-space label re-validates: force step for its wrench, its generalized force
    // about the joint, and rapier with the part on the joint reaching the target within 1 mm.
    let hands_dir = repo().join("manifests/hands").to_string_lossy().into_owned();
    let mut args = vec![
        "validate".to_string(),
        "--report".into(),
        out.join("validation.json").to_string_lossy().into_owned(),
        "--hands-dir".into(),
        hands_dir,
    ];
    args.extend(man["shards"].as_array().unwrap().iter().map(|s| out.join(s["file"].as_str().unwrap()).to_string_lossy().into_owned()));
    let v = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(v.status.success(), "{}", text(&v));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("validation.json")).unwrap()).unwrap();
    assert!(report["articulated"].as_u64().unwrap() > 0 && report["articulated"] == report["examples"], "{}", text(&v));
    assert_eq!(report["validated"], report["examples"], "joint-space labels fail to validate:\n{}", text(&v));
    // Recovery in joint space: NMS, initialization, refinement towards the generalized force,
    // and the joint physics with the refined forces.
    let recovered = report["recovered"].as_u64().unwrap();
    assert!(
        recovered * 4 >= report["examples"].as_u64().unwrap() * 3,
        "few joint-space labels recovered from their heatmap:\n{}",
        text(&v)
    );
}

#[test]
fn python_package_export_and_pictures() {
    let probe = Command::new(python()).args(["-c", "import contactforge"]).output().expect("python runs");
    assert!(
        probe.status.success(),
        "the contactforge Python package is not installed in .venv (scripts/python_package.sh builds it): {}",
        text(&probe)
    );
    let dir = scratch("python");
    let recipe = format!(
        r#"
name = "python"
seed = 5
shard_size = 6
foxglove = true
[[sources]]
procedural = {{ count = 2 }}
[scales]
count = 2
[decompose]
enabled = false
[rigid]
hands = ["{}"]
[rigid.params]
examples = 2
[mpm]
ropes = 1
[mpm.params]
particles = 800
examples = 3
materials = 1
horizon = 0.05
settle_time = 0.02
[cloth]
outlines = ["rectangle"]
spacing = 1.5
[cloth.params]
examples = 2
materials = 1
points = 128
settle_time = 1.5
release_time = 0.2
"#,
        repo().join("manifests/hands/forge_hand.toml").display()
    );
    std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    check_python_readers(&out);
    let manifest = manifest(&out);
    check_manifm_export(&dir, &out, &manifest);
    check_parquet_export(&dir, &out, &manifest);
    check_refine_from_files(&dir, &out);
    check_report(&out, &manifest);
    check_pictures(&out);
}

/// The Python package and its PyTorch wrappers read what the Rust reader reads.
fn check_python_readers(out: &Path) {
    let dump = out.join("rust-dump.jsonl");
    rust_dump(out, &dump);
    let o = Command::new(python()).arg(repo().join("tests/python_reader.py")).arg(out).arg(&dump).output().expect("python runs");
    println!("{}", text(&o));
    assert!(o.status.success(), "Python package checks failed:\n{}", text(&o));
    // The PyTorch wrappers with real DataLoader worker processes (scripts/test.sh installs torch).
    let o = Command::new(python()).arg(repo().join("tests/torch_loader.py")).arg(out).output().expect("python runs");
    println!("{}", text(&o));
    assert!(o.status.success(), "PyTorch wrapper checks failed (torch comes from requirements-test.txt):\n{}", text(&o));
}

fn check_manifm_export(dir: &Path, out: &Path, manifest: &serde_json::Value) {
    // ManiFM's layout, read back by a reader written against their field names.
    let export = dir.join("manifm");
    let mut args: Vec<String> = vec!["export".into(), "--format".into(), "manifm".into()];
    args.extend(
        manifest["shards"].as_array().unwrap().iter().map(|s| out.join(s["file"].as_str().unwrap()).to_string_lossy().into_owned()),
    );
    args.push(export.to_string_lossy().into_owned());
    let o = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", text(&o));
    let o = Command::new(python()).arg(repo().join("tests/manifm_export.py")).arg(&export).arg(out).output().expect("python runs");
    println!("{}", text(&o));
    assert!(o.status.success(), "ManiFM export checks failed:\n{}", text(&o));
}

/// The Parquet export equals the shards (pyarrow and DuckDB, tests/parquet_export.py), and
/// exporting again keeps every file (same bytes); a file lost is written again, identical.
fn check_parquet_export(dir: &Path, out: &Path, manifest: &serde_json::Value) {
    let export = dir.join("parquet");
    let mut args: Vec<String> = vec!["export".into(), "--format".into(), "parquet".into()];
    args.extend(
        manifest["shards"].as_array().unwrap().iter().map(|s| out.join(s["file"].as_str().unwrap()).to_string_lossy().into_owned()),
    );
    args.push(export.to_string_lossy().into_owned());
    let export_once = || {
        let o = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", text(&o));
        text(&o)
    };
    let first = export_once();
    assert!(first.contains(", 0 kept"), "{first}");
    let o = Command::new(python()).arg(repo().join("tests/parquet_export.py")).arg(&export).arg(out).output().expect("python runs");
    println!("{}", text(&o));
    assert!(
        o.status.success(),
        "Parquet export checks failed (pyarrow from requirements.txt, duckdb from requirements-test.txt):\n{}",
        text(&o)
    );
    let files = |d: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        let mut v: Vec<(PathBuf, Vec<u8>)> = Vec::new();
        for kind in std::fs::read_dir(d).unwrap() {
            for f in std::fs::read_dir(kind.unwrap().path()).unwrap() {
                let p = f.unwrap().path();
                v.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
        v.sort();
        v
    };
    let before = files(&export);
    let again = export_once();
    assert!(again.contains("(0 Parquet files written"), "a second export of the same shards rewrote files: {again}");
    std::fs::remove_file(&before[0].0).unwrap();
    let resumed = export_once();
    assert!(resumed.contains("(1 Parquet files written"), "{resumed}");
    assert_eq!(files(&export), before, "the export of the same shards must be byte-identical");
}

/// The wheel scripts/python_package.sh built installs into a fresh venv with nothing else from
/// this repository (numpy from PyPI), and the README's snippet reads the demo from there; the
/// package and `contactforge --version` print the same versions.
fn check_wheel_in_a_fresh_venv(dir: &Path, out: &Path) {
    let wheels: Vec<PathBuf> = std::fs::read_dir(repo().join("target/wheels"))
        .expect("scripts/python_package.sh builds target/wheels/contactforge-*.whl")
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("contactforge-") && p.extension().is_some_and(|e| e == "whl"))
        .collect();
    assert_eq!(wheels.len(), 1, "want one contactforge wheel in target/wheels: {wheels:?}");
    let venv = dir.join("fresh-venv");
    let o = Command::new(python()).args(["-m", "venv"]).arg(&venv).output().expect("python runs");
    assert!(o.status.success(), "{}", text(&o));
    let o = Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet", "--disable-pip-version-check"])
        .arg(&wheels[0])
        .output()
        .expect("pip runs");
    assert!(o.status.success(), "pip install of the wheel into a fresh venv failed:\n{}", text(&o));
    let snippet = r#"
import sys, contactforge
assert contactforge.__file__.startswith(sys.prefix), contactforge.__file__
ds = contactforge.Dataset(sys.argv[1], kind="rigid_example")
ex = ds[3]; heat = ex["heatmap"]; name = ex.meta["object_id"]
batch = ds.batch([0, 1, 2], names=["heatmap", "force_map"])
from contactforge.sampling import slot_indices
assert heat.dtype.name == "float32" and heat.shape == (2048,) and 0.0 <= heat.min() and heat.max() <= 1.0
assert batch["heatmap"].shape == (3, 2048) and batch["force_map"].shape == (3, 2048, 3)
print(contactforge.__version__, contactforge.SCHEMA_VERSION, len(ds))
"#;
    // Run from the scratch folder, so nothing of the repository is on the import path.
    let o = Command::new(venv.join("bin/python")).arg("-c").arg(snippet).arg(out).current_dir(dir).output().expect("python runs");
    assert!(o.status.success(), "the README snippet failed from the wheel:\n{}", text(&o));
    let printed = String::from_utf8_lossy(&o.stdout).trim().to_string();
    let fields: Vec<&str> = printed.split_whitespace().collect();
    let version = run(&["--version"]);
    let cli = String::from_utf8_lossy(&version.stdout).trim().to_string();
    assert_eq!(cli, format!("contactforge {} (shard schema v{})", fields[0], fields[1]), "package prints {printed:?}");
    assert!(wheels[0].file_name().unwrap().to_string_lossy().starts_with(&format!("contactforge-{}-", fields[0])));
}

fn check_refine_from_files(dir: &Path, out: &Path) {
    // `refine` on one stored label given as files (what a network's output would be): with the
    // mesh it refines; the pose never penetrates and the forces stay in their friction cones.
    let input = dir.join("refine-input.json");
    let o = Command::new(python())
        .args(["-c", r#"
import json, sys, contactforge
ds = contactforge.Dataset(sys.argv[1])
obj = next(ds[i] for i in range(len(ds)) if ds[i].kind == "object")
ex = next(ds[i] for i in range(len(ds)) if ds[i].kind == "rigid_example" and ds[i].meta["object_id"] == obj.meta["object_id"] and ds[i].meta["scale_index"] == obj.meta["scale_index"])
json.dump({"points": obj["points"].tolist(), "normals": obj["normals"].tolist(), "heatmap": ex["heatmap"].tolist(), "wrench": ex["wrench"].tolist(),
           "friction": float(ex["friction"]), "mesh": {"vertices": obj["mesh_vertices"].tolist(), "faces": obj["mesh_faces"].tolist()}}, open(sys.argv[2], "w"))
"#])
        .arg(out)
        .arg(&input)
        .output()
        .expect("python runs");
    assert!(o.status.success(), "{}", text(&o));
    let o = run(&["refine", input.to_str().unwrap(), "--hand", repo().join("manifests/hands/forge_hand.toml").to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let refined: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &refined["refined"];
    assert!(r["penetration"].as_f64().unwrap() <= 1e-3, "refine returned a penetrating pose: {r}");
    let mu =
        0.0f64.max(serde_json::from_slice::<serde_json::Value>(&std::fs::read(&input).unwrap()).unwrap()["friction"].as_f64().unwrap());
    for (f, n) in r["forces"].as_array().unwrap().iter().zip(r["contact_normals"].as_array().unwrap()) {
        let f: Vec<f64> = f.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let n: Vec<f64> = n.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let fn_ = (0..3).map(|a| f[a] * n[a]).sum::<f64>();
        let ft = (0..3).map(|a| (f[a] - fn_ * n[a]).powi(2)).sum::<f64>().sqrt();
        assert!(fn_ >= -1e-9 && ft <= mu * fn_ + 1e-6, "a refined force leaves its friction cone: {f:?} at normal {n:?}");
    }
    assert_eq!(r["forces"].as_array().unwrap().len(), refined["contacts"].as_array().unwrap().len());
}

fn check_report(out: &Path, manifest: &serde_json::Value) {
    // The HTML report: its counts agree with the shards, every chart is there, the gallery's
    // pictures are PNGs, and the sampled rigid labels re-validate.
    let o = run(&["report", out.to_str().unwrap(), "--gallery", "4", "--hands-dir", repo().join("manifests/hands").to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let html = std::fs::read_to_string(out.join("report/index.html")).unwrap();
    let records: u64 = manifest["shards"].as_array().unwrap().iter().map(|s| s["records"].as_u64().unwrap()).sum();
    assert!(text(&o).contains(&format!("{records} records")), "{}", text(&o));
    for title in [
        "records per kind",
        "rigid examples per hand",
        "contact normal force",
        "friction-cone use",
        "wrench force",
        "push force",
        "examples per motion",
        "validated per hand",
    ] {
        assert!(html.contains(title), "the report has no chart titled {title:?}");
    }
    assert!(html.matches("<svg").count() >= 12, "too few charts");
    let pictures: Vec<_> = std::fs::read_dir(out.join("report/gallery")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(pictures.len(), 4);
    for p in &pictures {
        let bytes = std::fs::read(p).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(html.contains(&format!("gallery/{}", p.file_name().unwrap().to_str().unwrap())));
    }
    // Every contact force of the run lies inside its friction cone, and the page says so.
    let (inside, all) = html.split(" contact forces lie inside").next().unwrap().rsplit("<p>").next().unwrap().split_once(" of ").unwrap();
    assert_eq!(inside, all, "the report counts contact forces outside their cone");
    assert!(html.contains("sampled examples validate"));
}

fn check_pictures(out: &Path) {
    // Spot-check pictures of every record kind: valid PNGs of the expected size, not blank.
    let shard = out.join("shards/shard-00000.mcap");
    for index in 0..3 {
        let png = out.join(format!("record-{index}.png"));
        let o = run(&["inspect", shard.to_str().unwrap(), "--index", &index.to_string(), "--png", png.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", png.display());
        assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 960);
        assert!(bytes.len() > 2000, "{} looks blank ({} bytes)", png.display(), bytes.len());
    }
}

/// `shard_compression = "none"` (shards for training-time reads) stores the same records: the
/// Rust reader prints the same, the independent checker (Foxglove's `mcap` reader) passes, and
/// the Python package reads equal arrays; only the chunks, and so the shard sizes, differ.
#[test]
fn uncompressed_shards_hold_the_same_records() {
    let dir = scratch("uncompressed");
    let make = |compression: &str| {
        let recipe = format!(
            "name = \"raw\"\nseed = 9\nshard_size = 8\nshard_compression = \"{compression}\"\n[[sources]]\nprocedural = {{ count = 1 }}\n\
             [scales]\ncount = 2\n[decompose]\nenabled = false\n[rigid]\nhands = [\"{}\"]\n[rigid.params]\nexamples = 2\n\
             [mpm]\nropes = 1\n[mpm.params]\nparticles = 800\nexamples = 2\nmaterials = 1\nhorizon = 0.05\nsettle_time = 0.02\n",
            repo().join("manifests/hands/forge_hand.toml").display()
        );
        std::fs::write(dir.join(format!("{compression}.toml")), recipe).unwrap();
        let out = dir.join(compression);
        let o = run(&["run", dir.join(format!("{compression}.toml")).to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        out
    };
    let (lz4, raw) = (make("lz4"), make("none"));
    let (a, b) = (dir.join("lz4.jsonl"), dir.join("none.jsonl"));
    rust_dump(&lz4, &a);
    rust_dump(&raw, &b);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "the records differ between lz4 and uncompressed shards");
    check_shards(&raw, &[]);
    let size = |run: &Path| shard_bytes(run).iter().map(|(_, b)| b.len()).sum::<usize>();
    assert!(size(&raw) > size(&lz4), "uncompressed shards ({} bytes) should be larger than LZ4 ones ({})", size(&raw), size(&lz4));
    let o = Command::new(python())
        .args([
            "-c",
            r#"
import sys, numpy as np, contactforge
a, b = contactforge.Dataset(sys.argv[1]), contactforge.Dataset(sys.argv[2])
assert len(a) == len(b) > 0
for i in range(len(a)):
    x, y = a[i], b[i]
    assert x.meta == y.meta and sorted(x) == sorted(y)
    for k in x:
        assert x[k].dtype == y[k].dtype and np.array_equal(x[k], y[k]), (i, k)
print(len(a), "records read alike")
"#,
        ])
        .arg(&lz4)
        .arg(&raw)
        .output()
        .expect("python runs");
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn ray_run_killed_midway_and_rerun_matches_a_single_machine_run() {
    let probe = Command::new(python()).args(["-c", "import ray"]).output().expect("python runs");
    assert!(probe.status.success(), "ray is not installed in .venv (scripts/setup.sh installs requirements.txt): {}", text(&probe));
    let dir = scratch("ray");
    // One object per shard (1 scale x (1 object record + 3 examples) = shard_size), then a
    // rope's shard and a garment's: 8 shards, 4 per worker.
    let recipe = format!(
        r#"
name = "ray"
seed = 3
shard_size = 4
[[sources]]
procedural = {{ count = 6 }}
[scales]
count = 1
[decompose]
enabled = false
[rigid]
hands = ["{}"]
[rigid.params]
examples = 3
[mpm]
ropes = 1
[mpm.params]
particles = 800
examples = 2
materials = 1
horizon = 0.05
settle_time = 0.02
[cloth]
outlines = ["rectangle"]
spacing = 1.5
[cloth.params]
examples = 1
materials = 1
points = 128
settle_time = 1.5
release_time = 0.2
"#,
        repo().join("manifests/hands/forge_hand.toml").display()
    );
    let recipe_path = dir.join("recipe.toml");
    std::fs::write(&recipe_path, recipe).unwrap();
    let single = dir.join("single");
    let o = run(&["run", recipe_path.to_str().unwrap(), "--out", single.to_str().unwrap(), "--threads", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(manifest(&single)["shards"].as_array().unwrap().len(), 8);

    // Two workers writing their slices into separate directories also give the same files.
    for i in 0..2 {
        let part = dir.join(format!("part{i}"));
        let o = run(&["run", recipe_path.to_str().unwrap(), "--out", part.to_str().unwrap(), "--shard", &format!("{i}/2")]);
        assert!(o.status.success(), "{}", text(&o));
        let files = shard_bytes(&part);
        assert_eq!(files.len(), 4, "worker {i} of 2 should write 4 of the 8 shards");
        for (name, bytes) in files {
            let k: usize = name["shard-".len()..name.len() - ".mcap".len()].parse().unwrap();
            assert_eq!(k % 2, i, "{name} does not belong to worker {i}");
            assert!(bytes == std::fs::read(single.join("shards").join(&name)).unwrap(), "{name} differs from the single-machine run");
        }
    }
    let bad = run(&["run", recipe_path.to_str().unwrap(), "--out", dir.join("bad").to_str().unwrap(), "--shard", "2/2"]);
    assert!(!bad.status.success() && text(&bad).contains("is not i/n"), "{}", text(&bad));

    let o = Command::new(python())
        .arg(repo().join("tests/ray_kill_rerun.py"))
        .args([&recipe_path, &single, &dir])
        .arg("--binary")
        .arg(exe())
        .output()
        .expect("python runs");
    println!("{}", text(&o));
    assert!(o.status.success(), "Ray kill-and-rerun check failed:\n{}", text(&o));
    // `status` on the distributed run reads the workers' shard reports.
    let st = run(&["status", dir.join("ray").to_str().unwrap()]);
    assert!(st.status.success() && text(&st).contains("complete, 8 shards"), "{}", text(&st));
}

/// Copies a folder tree (the recipe's folder: a stand-in for a checkout living elsewhere).
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

#[test]
fn demo_shards_do_not_depend_on_where_the_run_starts() {
    let probe = Command::new(python()).args(["-c", "import ray"]).output().expect("python runs");
    assert!(probe.status.success(), "ray is not installed in .venv (scripts/setup.sh installs requirements.txt): {}", text(&probe));
    let dir = scratch("anywhere");
    let recipe = repo().join("manifests/demo.toml");
    let start = |cwd: &Path, recipe: &str, out: &Path| {
        let o = Command::new(exe())
            .current_dir(cwd)
            .args(["run", recipe, "--out", out.to_str().unwrap(), "--threads", "2"])
            .output()
            .expect("contactforge starts");
        assert!(o.status.success(), "run {recipe} from {}: {}", cwd.display(), text(&o));
    };
    // (a) From the project root with a relative recipe path, as scripts/demo.sh does.
    let root_run = dir.join("root");
    start(&repo(), "manifests/demo.toml", &root_run);
    let reference = shard_bytes(&root_run);
    assert!(reference.len() >= 10, "the demo should write its 13 shards, found {}", reference.len());
    // The demo's shards are pinned: a refactor must leave them byte-identical. A change that
    // alters them on purpose (SCHEMA.md too: every shard embeds it as its schema text) updates
    // tests/data/demo_shards.sha256 (`sha256sum` of the demo's shards) and says so.
    let pinned = std::fs::read_to_string(repo().join("tests/data/demo_shards.sha256")).unwrap();
    let got: String = reference
        .iter()
        .map(|(name, bytes)| {
            use sha2::Digest;
            format!("{}  {name}\n", hex::encode(sha2::Sha256::digest(bytes)))
        })
        .collect();
    assert!(got == pinned, "the demo's shards differ from tests/data/demo_shards.sha256:\n{got}");
    // The wheel, installed into a fresh venv, reads the demo.
    check_wheel_in_a_fresh_venv(&dir, &root_run);
    // (b) From another folder with an absolute recipe path.
    let elsewhere = dir.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let absolute_run = dir.join("absolute");
    start(&elsewhere, recipe.to_str().unwrap(), &absolute_run);
    // (b) computed everything again; (c) and (d) start from (a)'s cache (its keys hold content
    // hashes, never paths), so they test what paths can still reach: sources, hand files,
    // layout and the shard bytes, in a fraction of the time.
    // (c) A copy of the recipe's folder (recipe and hands) somewhere else, run by a relative path
    // from yet another folder.
    copy_tree(&repo().join("manifests"), &dir.join("copy/checkout/manifests"));
    let copy_run = dir.join("copy-run");
    copy_tree(&root_run.join("cache"), &copy_run.join("cache"));
    start(&dir.join("copy"), "checkout/manifests/demo.toml", &copy_run);
    // (d) Through Ray, two workers of one thread each (the script makes the recipe path absolute).
    let ray_run = dir.join("ray");
    copy_tree(&root_run.join("cache"), &ray_run.join("cache"));
    let o = Command::new(python())
        .current_dir(&elsewhere)
        .arg(repo().join("scripts/ray_generate.py"))
        .arg(&recipe)
        .args(["--out", ray_run.to_str().unwrap(), "--workers", "2", "--threads", "1", "--num-cpus", "2", "--binary", exe()])
        .output()
        .expect("python runs");
    assert!(o.status.success(), "ray_generate.py: {}", text(&o));
    // The demo's labels pass the independent check of exact hand geometry: no link in the object
    // or in another link (palm included) beyond 1 mm, idle fingers touching nothing.
    let o = Command::new(python())
        .arg(repo().join("tests/check_shards.py"))
        .arg(root_run.join("shards"))
        .args(["--examples", "--hands", "forge_hand"])
        .output()
        .expect("python runs");
    println!("{}", text(&o));
    assert!(o.status.success(), "demo labels fail the independent check:\n{}", text(&o));
    for (label, run_dir) in
        [("absolute path from another folder", &absolute_run), ("copy of the checkout", &copy_run), ("ray_generate.py", &ray_run)]
    {
        let files = shard_bytes(run_dir);
        let names = |v: &[(String, Vec<u8>)]| v.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
        assert_eq!(names(&files), names(&reference), "{label}: other shard files");
        for ((name, bytes), (_, want)) in files.iter().zip(&reference) {
            assert!(bytes == want, "{label}: {name} differs from the run started at the project root");
        }
    }
}

#[test]
fn validate_works_from_the_shard_alone_and_refuses_another_hand() {
    let dir = scratch("self-describing");
    let hand_dir = dir.join("myhands");
    std::fs::create_dir_all(&hand_dir).unwrap();
    for f in ["forge_hand.toml", "forge_hand.urdf"] {
        std::fs::copy(repo().join("manifests/hands").join(f), hand_dir.join(f)).unwrap();
    }
    let recipe =
        "name = \"alone\"\nseed = 4\n[[sources]]\nprocedural = { count = 2 }\n[scales]\nvalues = [0.12]\n[decompose]\nenabled = false\n\
                  [rigid]\nhands = [\"myhands/forge_hand.toml\"]\n[rigid.params]\nexamples = 3\n";
    std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let shard = out.join("shards/shard-00000.mcap");
    // The hand's files are gone: validate rebuilds it from the shard.
    std::fs::remove_dir_all(&hand_dir).unwrap();
    let v = run(&["validate", shard.to_str().unwrap()]);
    let t = text(&v);
    assert!(v.status.success(), "{t}");
    let line = t.lines().find(|l| l.starts_with("validated ")).unwrap_or_else(|| panic!("{t}"));
    let counts: Vec<usize> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    assert!(counts.len() >= 2 && counts[1] > 0 && counts[0] * 10 >= counts[1] * 9, "validated too few from the shard alone: {line}");
    // A config of the same name but other content is refused, naming both.
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::copy(repo().join("manifests/hands/forge_hand.urdf"), other.join("forge_hand.urdf")).unwrap();
    let config = std::fs::read_to_string(repo().join("manifests/hands/forge_hand.toml"))
        .unwrap()
        .replace("backoff = [0.08, 0.13]", "backoff = [0.08, 0.14]");
    std::fs::write(other.join("forge_hand.toml"), config).unwrap();
    let v = run(&["validate", shard.to_str().unwrap(), "--hands-dir", other.to_str().unwrap()]);
    assert!(!v.status.success() && text(&v).contains("refusing") && text(&v).contains("forge_hand"), "{}", text(&v));
    // The same config is accepted.
    let v = run(&["validate", shard.to_str().unwrap(), "--hands-dir", repo().join("manifests/hands").to_str().unwrap()]);
    assert!(v.status.success(), "{}", text(&v));
}

#[test]
fn bench_refine_skips_an_object_the_stages_refuse_and_measures_the_rest() {
    let dir = scratch("bench-skip");
    // A flat plate (refused: too flat) and a box, as OBJ files.
    let write_box = |name: &str, s: [f64; 3]| {
        let mut text = String::new();
        for x in [0.0, 1.0] {
            for y in [0.0, 1.0] {
                for z in [0.0, 1.0] {
                    text.push_str(&format!("v {} {} {}\n", x * s[0], y * s[1], z * s[2]));
                }
            }
        }
        for q in [[1, 3, 4, 2], [5, 6, 8, 7], [1, 2, 6, 5], [3, 7, 8, 4], [1, 5, 7, 3], [2, 4, 8, 6]] {
            text.push_str(&format!("f {} {} {}\nf {} {} {}\n", q[0], q[1], q[2], q[0], q[2], q[3]));
        }
        std::fs::write(dir.join(name), text).unwrap();
    };
    write_box("a_plate.obj", [1.0, 1.0, 0.0005]);
    write_box("b_box.obj", [1.0, 0.8, 0.6]);
    let hand = repo().join("manifests/hands/forge_hand.toml");
    let o = run(&[
        "bench-refine",
        dir.to_str().unwrap(),
        "--hand",
        hand.to_str().unwrap(),
        "--objects",
        "2",
        "--examples",
        "2",
        "--articulated",
        "1",
    ]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("skipped") && t.contains("a_plate.obj") && t.contains("1 measured, 1 skipped"), "{t}");
    assert!(t.contains("forge_hand: success task-oriented"), "the box must still be measured:\n{t}");
    // The articulated object (a lidded box) is measured in joint space, Table II and recovery.
    assert!(t.contains("forge_hand: articulated, success task-oriented"), "no articulated Table II line:\n{t}");
    assert!(t.contains("forge_hand: articulated, recovered from the heatmap alone"), "no articulated recovery line:\n{t}");
}

/// A unit cube with its top missing (bottom and four sides), as an OBJ file.
fn write_open_box(path: &Path) {
    let mut obj = String::new();
    for i in 0..8 {
        obj += &format!("v {} {} {}\n", i & 1, (i >> 1) & 1, (i >> 2) & 1);
    }
    for f in [[1, 3, 2], [2, 3, 4], [1, 2, 5], [2, 6, 5], [3, 7, 4], [4, 7, 8], [1, 5, 3], [3, 5, 7], [2, 4, 6], [4, 8, 6]] {
        obj += &format!("f {} {} {}\n", f[0], f[1], f[2]);
    }
    std::fs::write(path, obj).unwrap();
}

#[test]
fn an_open_box_still_gets_convex_pieces() {
    // An open cube (its top missing) is rebuilt watertight (hole filling is off here, so that
    // the rebuilt route is what runs whatever its limit); CoACD has aborted on such a box, and
    // then the run retries with preprocessing forced on, then takes the piece's hull.
    let dir = scratch("open-box");
    write_open_box(&dir.join("open_box.obj"));
    let recipe = "name = \"open\"\n[[sources]]\nfiles = [\"open_box.obj\"]\n[scales]\ncount = 1\n[remesh]\nfill_holes_up_to = 0\n\
                  [decompose.coacd]\nthreshold = 0.1\npreprocess_resolution = 30\nmcts_iterations = 60\nmcts_nodes = 10\n";
    std::fs::write(dir.join("recipe.toml"), recipe).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let m = manifest(&out);
    let object = &m["objects"]["open_box_obj"];
    assert_eq!(object["status"], "done", "{object}");
    assert_eq!(object["stages"]["decompose"]["status"], "done", "{object}");
    check_shards(&out, &["--pieces"]);
}

#[test]
fn every_stage_stops_at_its_time_limit_and_a_timeout_is_not_cached() {
    // An open box (rebuilt through the winding field), a rope and a garment, each under a time
    // limit no work fits in: each fails naming the key that sets its limit, and the run says so.
    let dir = scratch("time-limits");
    write_open_box(&dir.join("open_box.obj"));
    let body = "name = \"limits\"\n[[sources]]\nfiles = [\"open_box.obj\"]\n[scales]\ncount = 1\n[decompose]\nenabled = false\n";
    let parts = |limit: &str| {
        format!(
            "[objects]\ntimeout_s = {limit}\n[mpm]\nropes = 1\ntimeout_s = {limit}\n[mpm.params]\nexamples = 1\nmaterials = 1\n\
             [cloth]\noutlines = [\"rectangle\"]\ntimeout_s = {limit}\n[cloth.params]\nexamples = 1\nmaterials = 1\n"
        )
    };
    std::fs::write(dir.join("recipe.toml"), format!("{body}{}", parts("1e-6"))).unwrap();
    let out = dir.join("run");
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let m = manifest(&out);
    let object = &m["objects"]["open_box_obj"];
    assert_eq!(object["status"], "failed", "{object}");
    let reason = object["reason"].as_str().unwrap();
    assert!(reason.contains("objects.timeout_s") && reason.contains("time limit"), "{reason}");
    for (section, key) in [("deformables", "mpm.timeout_s"), ("cloth", "cloth.timeout_s")] {
        let jobs = m[section].as_object().unwrap();
        assert_eq!(jobs.len(), 1, "{section}: {jobs:?}");
        let job = jobs.values().next().unwrap();
        assert_eq!(job["status"], "failed", "{job}");
        assert!(job["reason"].as_str().unwrap().contains(key), "{job}");
    }
    assert!(text(&o).contains("objects.timeout_s"), "{}", text(&o));
    // A timeout depends on the machine, so nothing of it was cached: with room to work, the same
    // run directory finishes every item.
    std::fs::write(dir.join("recipe.toml"), format!("{body}{}", parts("600"))).unwrap();
    let o = run(&["run", dir.join("recipe.toml").to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let m = manifest(&out);
    assert_eq!(m["objects"]["open_box_obj"]["status"], "done", "{}", m["objects"]);
    for section in ["deformables", "cloth"] {
        assert!(m[section].as_object().unwrap().values().all(|j| j["status"] == "done"), "{}", m[section]);
    }
}

/// Pids of the processes whose parent is `parent` and whose command line contains `marker`.
fn children_with(parent: u32, marker: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
        // Fields after the parenthesized command name: state, ppid, ...
        let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
        let ppid: Option<u32> = after.split_whitespace().nth(1).and_then(|p| p.parse().ok());
        let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        if ppid == Some(parent) && String::from_utf8_lossy(&cmdline).contains(marker) {
            out.push(pid);
        }
    }
    out
}

/// Whether `pid` is a live process (not gone and not a zombie).
fn alive(pid: u32) -> bool {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let state = stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next()).unwrap_or("");
    !stat.is_empty() && state != "Z"
}

#[test]
fn decomposition_worker_dies_with_a_killed_run() {
    let dir = scratch("orphan");
    // CoACD at its defaults spends seconds on a procedural object: the run is killed meanwhile.
    let recipe = dir.join("recipe.toml");
    std::fs::write(&recipe, "name = \"orphan\"\n[[sources]]\nprocedural = { count = 2 }\n[scales]\ncount = 1\n").unwrap();
    let out = dir.join("run");
    let mut child = Command::new(exe())
        .args(["run", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let workers = loop {
        let found = children_with(child.id(), "__decompose");
        if !found.is_empty() {
            break found;
        }
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its decomposition worker was seen");
        assert!(start.elapsed() < Duration::from_secs(120), "no decomposition worker started");
        std::thread::sleep(Duration::from_millis(10));
    };
    child.kill().unwrap(); // SIGKILL: no chance to clean up
    child.wait().unwrap();
    let gone = (0..300).any(|_| {
        std::thread::sleep(Duration::from_millis(10));
        workers.iter().all(|&w| !alive(w))
    });
    assert!(gone, "decomposition workers {workers:?} outlived their killed run");
}

#[test]
fn a_recipe_of_garments_alone_runs() {
    let dir = scratch("cloth-only");
    let recipe = dir.join("recipe.toml");
    std::fs::write(
        &recipe,
        "name = \"cloth-only\"\nshard_size = 8\n[cloth]\noutlines = [\"rectangle\"]\nspacing = 1.0\n\
         [cloth.params]\nexamples = 1\nmaterials = 1\npoints = 128\nsettle_time = 1.5\nrelease_time = 0.2\n",
    )
    .unwrap();
    let out = dir.join("run");
    let o = run(&["run", recipe.to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let man = manifest(&out);
    assert_eq!(man["complete"], true);
    assert!(man["objects"].as_object().is_none_or(|o| o.is_empty()), "{man}");
    let shards = shard_bytes(&out);
    assert_eq!(shards.len(), 1, "one garment, one shard");
    check_shards(&out, &["--cloth"]);
}

/// Pushes whose body is still moving at the horizon are counted by `status` and kept with
/// `at_rest` false, or left out with `drop_moving = true`: the second run's records are exactly
/// the first run's at-rest ones.
#[test]
fn examples_still_moving_at_the_horizon_are_counted_and_can_be_dropped() {
    let dir = scratch("moving");
    let make = |drop: bool| {
        // A horizon shorter than most relaxations leaves some pushes moving.
        let recipe = format!(
            "name = \"moving\"\nseed = 4\n[mpm]\nropes = 2\ndrop_moving = {drop}\n[mpm.params]\nparticles = 800\nexamples = 6\nmaterials = 2\n\
             horizon = 0.12\nsettle_time = 0.1\n"
        );
        let path = dir.join(format!("drop-{drop}.toml"));
        std::fs::write(&path, recipe).unwrap();
        let out = dir.join(format!("drop-{drop}"));
        let o = run(&["run", path.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        let jsonl = dir.join(format!("drop-{drop}.jsonl"));
        rust_dump(&out, &jsonl);
        let records: Vec<serde_json::Value> =
            std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        let status = run(&["status", out.to_str().unwrap()]);
        assert!(status.status.success(), "{}", text(&status));
        (records, String::from_utf8_lossy(&status.stdout).to_string())
    };
    // `inspect --json` gives each tensor's SHA-256; at_rest is one byte, 1 when at rest.
    let rest_sha = format!("{:x}", <sha2::Sha256 as sha2::Digest>::digest([1u8]));
    let at_rest = |r: &serde_json::Value| r["tensors"]["at_rest"]["sha256"].as_str() == Some(rest_sha.as_str());
    let (kept, kept_status) = make(false);
    let moving = kept.iter().filter(|r| !at_rest(r)).count();
    assert!(moving > 0 && moving < kept.len(), "{moving} of {} pushes still moving: the test needs some of each", kept.len());
    assert!(kept_status.contains(&format!("{moving} still moving at the horizon (kept")), "{kept_status}");
    let (dropped, dropped_status) = make(true);
    assert!(dropped.iter().all(at_rest), "a moving push was written despite drop_moving");
    assert!(dropped_status.contains(&format!("{moving} more still moving at the horizon and left out")), "{dropped_status}");
    let key = |r: &serde_json::Value| (r["meta"]["body_id"].clone(), r["meta"]["example_index"].clone(), r["tensors"].clone());
    let expected: Vec<_> = kept.iter().filter(|r| at_rest(r)).map(key).collect();
    assert_eq!(dropped.iter().map(key).collect::<Vec<_>>(), expected, "the kept records differ from the first run's at-rest ones");
}

#[test]
fn plan_counts_assumed_garment_files_and_times_a_layered_garment_without_them() {
    let dir = scratch("plan");
    let recipe = dir.join("recipe.toml");
    let body = demo_like()
        .replace("[decompose.coacd]", "[decompose]\nenabled = false\n[decompose.coacd]")
        .replace("[cloth]\noutlines = [\"tshirt\"]", "[cloth]\nglob = \"garments/*.obj\"\noutlines = [\"tshirt\"]\nper_outline = 2");
    std::fs::write(&recipe, body).unwrap();
    let out = run(&["plan", recipe.to_str().unwrap(), "--objects", "5", "--garments", "7"]);
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    // 7 assumed files + 2 procedural T-shirts, 2 examples each.
    assert!(t.contains("cloth examples: at most 18 (9 garments: 7 garment files assumed (the glob matches 0 now) and 2 procedural"), "{t}");
    assert!(t.contains("a layered procedural T-shirt"), "{t}");
    let total: f64 = t
        .split(" CPU-s in all)")
        .next()
        .and_then(|s| s.rsplit('(').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no total in {t}"));
    // The total holds the cloth part: 9 garments at the timed per-garment cost.
    let per_garment: f64 = t
        .lines()
        .find(|l| l.contains("CPU-s per garment"))
        .and_then(|l| l.split(" CPU-s per garment").next())
        .and_then(|s| s.rsplit(", ").next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("no per-garment cost in {t}"));
    // (Printed to the second, so a cheap garment can read 0.)
    assert!(total >= 9.0 * (per_garment - 0.5), "total {total}, {per_garment} per garment: {t}");
    let per_example: f64 = t
        .lines()
        .find(|l| l.trim_start().starts_with("cloth:"))
        .and_then(|l| l.split(" CPU-s per example").next())
        .and_then(|s| s.split_whitespace().last())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no per-example cost in {t}"));
    assert!(per_example > 0.0, "{t}");
    assert!(t.contains("CPU-hours by part: objects "), "{t}");
}
