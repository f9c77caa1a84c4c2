//! Loading hands: the config TOML, its URDF and every mesh the URDF names. All file access for
//! hands happens here; the model itself is built in `stages::hand`.

use crate::input::python;
use anyhow::Context;
use contactforge_stages::hand::collision::Allowed;
use contactforge_stages::hand::spec::HandSpec;
use contactforge_stages::hand::{geometry, HandModel};
use contactforge_stages::TriMesh;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A loaded hand and where it came from.
pub struct LoadedHand {
    /// Where the URDF was read from (for messages; depends on where the run started).
    pub urdf: PathBuf,
    /// The URDF path as the hand config wrote it (relative to the config's folder): what shards
    /// store, so they never carry the folder layout of whoever generated them.
    pub urdf_in_config: String,
    pub model: HandModel,
    /// sha256 over the config, the URDF and every mesh file, for cache keys.
    pub content_hash: String,
    /// The files the hand was built from, so a shard can carry them and be re-checked alone.
    pub sources: HandSources,
}

/// Everything a hand is built from: the config's and the URDF's text and the bytes of every
/// mesh file, keyed by the filename exactly as the URDF writes it.
#[derive(Clone, Debug, Default)]
pub struct HandSources {
    pub config_text: String,
    pub urdf_text: String,
    pub mesh_files: BTreeMap<String, Vec<u8>>,
}

pub fn read_spec(config: &Path) -> anyhow::Result<HandSpec> {
    let text = std::fs::read_to_string(config).with_context(|| format!("cannot read hand config {}", config.display()))?;
    parse_spec(&text).with_context(|| format!("invalid hand config {}", config.display()))
}

fn parse_spec(text: &str) -> anyhow::Result<HandSpec> {
    let de = toml::Deserializer::new(text);
    let spec: HandSpec = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        anyhow::anyhow!("at `{path}`: {}", e.into_inner().message())
    })?;
    spec.check()?;
    Ok(spec)
}

/// Loads a hand config, its URDF and meshes, and builds the model. Everything random about the
/// model (collision samples, spheres, the allowed-collision matrix's configurations, the rest
/// cloud) is seeded from the hand's content hash, so `run`, `validate`, `report`, `plan` and the
/// benches all see the same hand, whatever the recipe's seed.
pub fn load(config: &Path) -> anyhow::Result<LoadedHand> {
    let spec = read_spec(config)?;
    let folder = config.parent().unwrap_or(Path::new("."));
    let urdf = folder.join(&spec.urdf);
    let urdf_text = std::fs::read_to_string(&urdf).with_context(|| {
        format!(
            "hand {}: cannot read URDF {} (`urdf = {:?}` in {}, resolved against the config's folder {})",
            spec.name,
            urdf.display(),
            spec.urdf,
            config.display(),
            folder.display()
        )
    })?;
    let config_text = std::fs::read_to_string(config).with_context(|| format!("cannot read hand config {}", config.display()))?;
    let mut sources = HandSources { config_text, urdf_text, mesh_files: BTreeMap::new() };
    let files = mesh_filenames(
        &urdf_rs::read_from_string(&sources.urdf_text).map_err(|e| anyhow::anyhow!("{}: not a valid URDF: {e}", urdf.display()))?,
    );
    for (filename, link) in files {
        let path = resolve_mesh(&filename, &urdf).with_context(|| format!("{}: geometry of link `{link}`", urdf.display()))?;
        let bytes = std::fs::read(&path).with_context(|| format!("cannot read mesh {}", path.display()))?;
        sources.mesh_files.insert(filename, bytes);
    }
    build(spec, sources, urdf)
}

/// Rebuilds a hand from the sources a shard carries (the same model the run used: the same
/// bytes, hence the same content hash and seed).
pub fn from_sources(sources: HandSources, origin: &str) -> anyhow::Result<LoadedHand> {
    let spec = parse_spec(&sources.config_text).with_context(|| format!("invalid hand config in {origin}"))?;
    let urdf = PathBuf::from(origin).join(&spec.urdf);
    build(spec, sources, urdf)
}

/// Every mesh filename the URDF names (visual and collision), in order, each once, with the
/// first link that names it (for messages).
fn mesh_filenames(robot: &urdf_rs::Robot) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for link in &robot.links {
        let geoms = link.visual.iter().map(|v| &v.geometry).chain(link.collision.iter().map(|c| &c.geometry));
        for g in geoms {
            if let urdf_rs::Geometry::Mesh { filename, .. } = g {
                if !out.iter().any(|(f, _)| f == filename) {
                    out.push((filename.clone(), link.name.clone()));
                }
            }
        }
    }
    out
}

fn build(spec: HandSpec, sources: HandSources, urdf: PathBuf) -> anyhow::Result<LoadedHand> {
    let robot = urdf_rs::read_from_string(&sources.urdf_text).map_err(|e| anyhow::anyhow!("{}: not a valid URDF: {e}", urdf.display()))?;
    let mut hasher = Hasher::default();
    hasher.add(sources.config_text.as_bytes());
    hasher.add(sources.urdf_text.as_bytes());
    static SCRATCH: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = SCRATCH.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let scratch = std::env::temp_dir().join(format!("contactforge-hand-{}-{n}", std::process::id()));
    let mut mesh_file = |filename: &str| -> anyhow::Result<TriMesh> {
        let bytes = sources.mesh_files.get(filename).with_context(|| format!("mesh file `{filename}` missing from the hand's sources"))?;
        hasher.add(bytes);
        // trimesh reads by path and extension: give it the bytes under the same extension.
        let ext = Path::new(filename).extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default();
        std::fs::create_dir_all(&scratch)?;
        let path = scratch.join(format!("mesh.{ext}"));
        std::fs::write(&path, bytes)?;
        python::load_mesh(&path).with_context(|| format!("mesh `{filename}`"))
    };
    let geometry = geometry::from_urdf(&robot, &mut |f: &str| mesh_file(f).map_err(|e| format!("{e:#}")))
        .with_context(|| format!("{}", urdf.display()));
    let _ = std::fs::remove_dir_all(&scratch);
    let geometry = geometry?;
    let content_hash = hasher.finish();
    let model =
        HandModel::build(&spec, robot, &geometry, content_seed(&content_hash)).map_err(|e| anyhow::anyhow!("{}: {e}", urdf.display()))?;
    Ok(LoadedHand { urdf, urdf_in_config: spec.urdf.clone(), model, content_hash, sources })
}

/// The seed of everything derived from a hand: the first 8 bytes of its content hash.
fn content_seed(content_hash: &str) -> u64 {
    u64::from_str_radix(&content_hash[..16], 16).expect("sha256 hex")
}

#[derive(Default)]
struct Hasher(Vec<u8>);

impl Hasher {
    fn add(&mut self, bytes: &[u8]) {
        use sha2::{Digest, Sha256};
        self.0.extend_from_slice(&Sha256::digest(bytes));
    }
    fn finish(&self) -> String {
        use sha2::{Digest, Sha256};
        hex::encode(Sha256::digest(&self.0))
    }
}

/// `package://<pkg>/<rest>` is looked up next to the URDF (as `<rest>` and `<pkg>/<rest>`) and
/// in its parent folders; `file://` and plain paths are relative to the URDF's folder.
pub(crate) fn resolve_mesh(filename: &str, urdf: &Path) -> anyhow::Result<PathBuf> {
    let base = urdf.parent().unwrap_or(Path::new("."));
    let candidates: Vec<PathBuf> = if let Some(rest) = filename.strip_prefix("package://") {
        let (pkg, tail) = rest.split_once('/').unwrap_or((rest, ""));
        base.ancestors().flat_map(|dir| [dir.join(tail), dir.join(pkg).join(tail)]).collect()
    } else {
        let plain = filename.strip_prefix("file://").unwrap_or(filename);
        vec![base.join(plain)]
    };
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| anyhow::anyhow!("mesh file `{filename}` not found (looked in {})", candidates[0].display()))
}

/// `contactforge hand <config>`: what the model looks like, for checking a new config.
pub fn describe(config: &Path) -> anyhow::Result<()> {
    python::init();
    let hand = load(config)?;
    let m = &hand.model;
    println!("hand {} from {}", m.name, hand.urdf.display());
    println!("  {} links, {} joints, {} actuated variables", m.kin.links.len(), m.kin.joints.len(), m.kin.dof());
    for (v, (var, q)) in m.kin.variables.iter().zip(&m.rest).enumerate() {
        println!("    q[{v}] {:<28} [{:+.3}, {:+.3}]  rest {:+.3}", var.name, var.lower, var.upper, q);
    }
    let poses = m.poses(&m.rest);
    for (i, t) in m.tips.iter().enumerate() {
        let p = m.tip_position(&poses, i);
        println!("  tip {i} {:<20} at rest ({:+.4}, {:+.4}, {:+.4}) m, radius {:.4}", m.kin.links[t.link].name, p.x, p.y, p.z, t.radius);
    }
    for (label, q) in [
        ("lower", m.kin.variables.iter().map(|v| v.lower).collect::<Vec<_>>()),
        ("upper", m.kin.variables.iter().map(|v| v.upper).collect()),
    ] {
        let poses = m.poses(&q);
        let tips: Vec<String> = (0..m.tips.len())
            .map(|i| {
                let p = m.tip_position(&poses, i);
                format!("({:+.3}, {:+.3}, {:+.3})", p.x, p.y, p.z)
            })
            .collect();
        println!("  tips at the {label} limits: {}", tips.join(" "));
    }
    for g in &m.groups {
        println!("  finger group: tips {:?}, variables {:?}", g.tips, g.vars);
    }
    let a = m.approach;
    println!("  approach (palm frame) ({:+.3}, {:+.3}, {:+.3}); backoff {:?} m", a.x, a.y, a.z, m.backoff);
    let npts: usize = m.link_points.iter().map(Vec::len).sum();
    println!("  {npts} collision points (fast pre-filter), {} exact collision elements", m.exact.elements.len());
    let name = |l: usize| m.kin.links[l].name.as_str();
    println!(
        "  self-collision: {} link pairs checked exactly, {} allowed (allowed-collision matrix):",
        m.exact.checked.len(),
        m.exact.allowed.len()
    );
    for kind in [Allowed::Adjacent, Allowed::AtRest, Allowed::Always, Allowed::Never] {
        let pairs: Vec<String> =
            m.exact.allowed.iter().filter(|p| p.2 == kind).map(|&(a, b, _)| format!("{}-{}", name(a), name(b))).collect();
        if !pairs.is_empty() {
            println!("    {:<9} ({:>3}) {}", kind.as_str(), pairs.len(), pairs.join(" "));
        }
    }
    for w in &m.warnings {
        println!("  warning: {w}");
    }
    if m.warnings.is_empty() {
        println!("  no warnings");
    }
    println!("  rest cloud: {} points", m.cloud.points.len());
    Ok(())
}
