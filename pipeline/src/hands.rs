//! Loading hands: the config TOML, its URDF and every mesh the URDF names. All file access for
//! hands happens here; the model itself is built in `stages::hand`.

use crate::python;
use anyhow::Context;
use contactforge_stages::hand::spec::HandSpec;
use contactforge_stages::hand::{geometry, HandModel};
use contactforge_stages::TriMesh;
use std::path::{Path, PathBuf};

/// A loaded hand and where it came from.
pub struct LoadedHand {
    pub urdf: PathBuf,
    pub model: HandModel,
    /// sha256 over the config, the URDF and every mesh file, for cache keys.
    pub content_hash: String,
}

pub fn read_spec(config: &Path) -> anyhow::Result<HandSpec> {
    let text = std::fs::read_to_string(config).with_context(|| format!("cannot read hand config {}", config.display()))?;
    let de = toml::Deserializer::new(&text);
    let spec: HandSpec = serde_path_to_error::deserialize(de)
        .map_err(|e| {
            let path = e.path().to_string();
            anyhow::anyhow!("at `{path}`: {}", e.into_inner().message())
        })
        .with_context(|| format!("invalid hand config {}", config.display()))?;
    spec.check().map_err(anyhow::Error::msg).with_context(|| format!("invalid hand config {}", config.display()))?;
    Ok(spec)
}

pub fn load(config: &Path, seed: u64) -> anyhow::Result<LoadedHand> {
    let spec = read_spec(config)?;
    let urdf = config.parent().unwrap_or(Path::new(".")).join(&spec.urdf);
    let text = std::fs::read_to_string(&urdf).with_context(|| format!("hand {}: cannot read URDF {}", spec.name, urdf.display()))?;
    let robot = urdf_rs::read_from_string(&text).map_err(|e| anyhow::anyhow!("{}: not a valid URDF: {e}", urdf.display()))?;
    let mut hasher = Hasher::default();
    hasher.add(&std::fs::read(config)?);
    hasher.add(text.as_bytes());
    let mut mesh_file = |filename: &str| -> anyhow::Result<TriMesh> {
        let path = resolve_mesh(filename, &urdf)?;
        let bytes = std::fs::read(&path).with_context(|| format!("cannot read mesh {}", path.display()))?;
        hasher.add(&bytes);
        python::load_mesh(&path).with_context(|| format!("mesh {}", path.display()))
    };
    let geometry = geometry::from_urdf(&robot, &mut mesh_file).with_context(|| format!("{}", urdf.display()))?;
    let model = HandModel::build(&spec, robot, &geometry, seed).map_err(|e| anyhow::anyhow!("{}: {e}", urdf.display()))?;
    Ok(LoadedHand { urdf, model, content_hash: hasher.finish() })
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
    let hand = load(config, 0)?;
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
    for (label, q) in [("lower", m.kin.variables.iter().map(|v| v.lower).collect::<Vec<_>>()), ("upper", m.kin.variables.iter().map(|v| v.upper).collect())] {
        let poses = m.poses(&q);
        let tips: Vec<String> = (0..m.tips.len()).map(|i| { let p = m.tip_position(&poses, i); format!("({:+.3}, {:+.3}, {:+.3})", p.x, p.y, p.z) }).collect();
        println!("  tips at the {label} limits: {}", tips.join(" "));
    }
    for g in &m.groups {
        println!("  finger group: tips {:?}, variables {:?}", g.tips, g.vars);
    }
    let a = m.approach;
    println!("  approach (palm frame) ({:+.3}, {:+.3}, {:+.3}); backoff {:?} m", a.x, a.y, a.z, m.backoff);
    let npts: usize = m.link_points.iter().map(Vec::len).sum();
    println!("  {npts} collision points, {} spheres, {} self-collision pairs", m.spheres.len(), m.sphere_pairs.len());
    println!("  rest cloud: {} points", m.cloud.points.len());
    Ok(())
}
