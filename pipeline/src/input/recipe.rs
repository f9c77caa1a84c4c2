//! Dataset recipes: TOML files under `manifests/`. Unknown keys and bad values are refused with
//! the key path and the reason.

use anyhow::{bail, Context};
use contactforge_stages::decompose::CoacdParams;
use contactforge_stages::mpm::labels::MpmParams;
pub use contactforge_stages::object::{ObjectParams, Scales};
use contactforge_stages::remesh::RemeshParams;
use contactforge_stages::rigid::LabelParams;
use contactforge_stages::surface::CloudParams;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// Short name, used in shard metadata.
    pub name: String,
    /// Master seed: every random draw derives from it and the object id.
    #[serde(default)]
    pub seed: u64,
    /// Output (run) directory, relative to the working directory unless absolute.
    #[serde(default = "default_output")]
    pub output: PathBuf,
    /// Records per shard file (whole object-and-examples groups, so a shard may hold fewer).
    #[serde(default = "default_shard_size")]
    pub shard_size: usize,
    /// Also draw every example on Foxglove channels (`foxglove.PointCloud` with a `contact`
    /// field, `foxglove.SceneUpdate` force arrows), to open a shard in Foxglove or Lichtblick.
    #[serde(default)]
    pub foxglove: bool,
    /// How shard chunks are stored: `"lz4"` (default) or `"none"` (about a third larger, and
    /// random reads at training time skip the decoding). Left out of the recipe hash when it is
    /// the default, so older runs keep their shards.
    #[serde(default, skip_serializing_if = "is_lz4")]
    pub shard_compression: contactforge_shards::ChunkCompression,
    /// Where the objects come from (files, globs, procedural or articulated families, URDFs);
    /// may be empty when the recipe makes only ropes or garments.
    #[serde(default)]
    pub sources: Vec<Source>,
    #[serde(default)]
    pub scales: Scales,
    #[serde(default)]
    pub objects: ObjectParams,
    #[serde(default)]
    pub remesh: RemeshParams,
    #[serde(default)]
    pub decompose: DecomposeParams,
    #[serde(default)]
    pub cloud: CloudParams,
    /// Rigid contact labels (`[rigid]`); without this section only object records are written.
    /// The section's first name, `[labels]`, is still read; the recipe hash is taken over the
    /// first names of this and `[mpm]`, so runs begun before the rename keep their shards.
    #[serde(default, skip_serializing_if = "Option::is_none", alias = "labels", rename(serialize = "labels"))]
    pub rigid: Option<Rigid>,
    /// 3D deformable labels (`[mpm]`, MLS-MPM pushes; first named `[deformables]`, still read);
    /// without this section none are made.
    #[serde(default, skip_serializing_if = "Option::is_none", alias = "deformables", rename(serialize = "deformables"))]
    pub mpm: Option<Mpm>,
    /// Cloth labels (garments dropped flat, then dragged and folded); without this section none
    /// are made.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cloth: Option<Cloth>,
    /// Folder the recipe was read from; relative source paths start here.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

fn default_output() -> PathBuf {
    PathBuf::from("runs/out")
}
fn default_shard_size() -> usize {
    64
}

/// Where objects come from: exactly one of `glob`, `files`, `procedural`, `articulated` or `urdf`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Source {
    /// Glob of mesh files, relative to the recipe's folder.
    pub glob: Option<String>,
    /// Explicit mesh files, relative to the recipe's folder; a missing one is reported.
    pub files: Option<Vec<String>>,
    /// Built-in procedural shapes.
    pub procedural: Option<ProceduralSource>,
    /// Built-in articulated objects with one joint (a lidded box, a drawer, a door), labelled
    /// in joint space.
    pub articulated: Option<ProceduralSource>,
    /// Articulated objects as URDF files (a base and one revolute/prismatic joint), relative to
    /// the recipe's folder.
    pub urdf: Option<Vec<String>>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProceduralSource {
    /// How many shapes to draw from the built-in family (boxes, spheres, superquadrics, ...).
    pub count: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DecomposeParams {
    pub enabled: bool,
    pub coacd: CoacdParams,
}

impl Default for DecomposeParams {
    fn default() -> Self {
        Self { enabled: true, coacd: CoacdParams::default() }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rigid {
    /// Hand configs (manifests/hands/*.toml), relative to the recipe's folder.
    pub hands: Vec<String>,
    #[serde(default)]
    pub params: LabelParams,
}

/// Bodies for the MLS-MPM stage: some of the recipe's objects (their watertight meshes) and
/// procedural ropes, each labelled with `params.examples` pushes.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mpm {
    /// How many of the recipe's objects, in id order among those that prepare cleanly, also
    /// become deformable bodies.
    #[serde(default)]
    pub objects: usize,
    /// Procedural ropes (thin capsules lying on the ground).
    #[serde(default)]
    pub ropes: usize,
    /// Rope length in the simulation domain (the unit cube), and the radius range it is drawn from.
    #[serde(default = "default_rope_length")]
    pub rope_length: f64,
    #[serde(default = "default_rope_radius")]
    pub rope_radius: [f64; 2],
    #[serde(default)]
    pub params: MpmParams,
    /// Leave out of the shards the pushes whose body is still moving at the horizon (their
    /// target is taken mid-motion). Kept by default, with `at_rest` false in the record.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub drop_moving: bool,
    /// Time limit of one body's labels, in seconds: past it the job is reported failed and not
    /// cached. Left out of the recipe hash: it does not change what a finished job makes.
    #[serde(default = "default_job_timeout", skip_serializing)]
    pub timeout_s: f64,
}

/// Garments for cloth labels: mesh files and/or procedural outlines, each labelled with
/// `params.examples` drags and folds.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cloth {
    /// Glob of garment mesh files, relative to the recipe's folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub glob: Option<String>,
    /// Explicit garment mesh files, relative to the recipe's folder.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub files: Vec<String>,
    /// Procedural garments: `per_outline` of each listed outline (rectangle, tshirt, trousers),
    /// each with its own width-to-height ratio.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub outlines: Vec<contactforge_stages::cloth::garment::Outline>,
    #[serde(default = "default_per_outline")]
    pub per_outline: usize,
    /// Triangle size of procedural garments (du; 0.3 gives about 500 vertices on a T-shirt).
    #[serde(default = "default_outline_spacing")]
    pub spacing: f64,
    #[serde(default)]
    pub garment: contactforge_stages::cloth::garment::GarmentParams,
    #[serde(default)]
    pub params: contactforge_stages::cloth::labels::ClothParams,
    /// Leave out of the shards the drags and folds whose garment is still moving at the
    /// horizon. Kept by default, with `at_rest` false in the record.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub drop_moving: bool,
    /// Time limit of one garment's labels, in seconds: past it the job is reported failed and not
    /// cached. Left out of the recipe hash: it does not change what a finished job makes.
    #[serde(default = "default_job_timeout", skip_serializing)]
    pub timeout_s: f64,
}

fn default_job_timeout() -> f64 {
    1800.0
}
fn default_per_outline() -> usize {
    1
}
fn default_outline_spacing() -> f64 {
    0.3
}

fn default_rope_length() -> f64 {
    0.5
}
fn default_rope_radius() -> [f64; 2] {
    [0.018, 0.03]
}

impl Recipe {
    pub fn load(path: &Path) -> anyhow::Result<Recipe> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read recipe {}", path.display()))?;
        let mut recipe = Recipe::parse(&text).with_context(|| format!("invalid recipe {}", path.display()))?;
        recipe.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Ok(recipe)
    }

    pub fn parse(text: &str) -> anyhow::Result<Recipe> {
        let de = toml::Deserializer::new(text);
        let recipe: Recipe = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            anyhow::anyhow!("at `{path}`: {}", e.into_inner().message())
        })?;
        recipe.check()?;
        Ok(recipe)
    }

    /// Value checks that types alone cannot express, each naming its key.
    fn check(&self) -> anyhow::Result<()> {
        let fail = |key: &str, why: String| -> anyhow::Result<()> { bail!("at `{key}`: {why}") };
        let ropes = self.mpm.as_ref().map_or(0, |d| d.ropes);
        if self.sources.is_empty() && ropes == 0 && self.cloth.is_none() {
            fail("sources", "name at least one source (or ask for ropes under [mpm], or garments under [cloth])".into())?;
        }
        for (i, s) in self.sources.iter().enumerate() {
            let set = [s.glob.is_some(), s.files.is_some(), s.procedural.is_some(), s.articulated.is_some(), s.urdf.is_some()]
                .iter()
                .filter(|&&b| b)
                .count();
            if set != 1 {
                fail(&format!("sources[{i}]"), format!("give exactly one of glob, files, procedural, articulated, urdf (found {set})"))?;
            }
        }
        if self.shard_size == 0 {
            fail("shard_size", "must be at least 1".into())?;
        }
        let sc = &self.scales;
        match &sc.values {
            Some(v) if v.is_empty() || v.len() > 64 || v.iter().any(|x| !(*x > 0.0 && *x <= 10.0)) => {
                fail("scales.values", format!("must be 1 to 64 sizes in (0, 10] m, got {v:?}"))?
            }
            None if !(sc.min > 0.0 && sc.max >= sc.min && sc.max <= 10.0 && (1..=64).contains(&sc.count)) => fail(
                "scales",
                format!("need count in 1..=64 and 0 < min <= max <= 10 m (got count {}, min {}, max {})", sc.count, sc.min, sc.max),
            )?,
            _ => {}
        }
        // Each stage's parameters check themselves; the key comes back with its section.
        self.objects.validate().map_err(|e| e.within("objects"))?;
        self.remesh.validate().map_err(|e| e.within("remesh"))?;
        self.decompose.coacd.validate().map_err(|e| e.within("decompose.coacd"))?;
        self.cloud.validate().map_err(|e| e.within("cloud"))?;
        if let Some(l) = &self.rigid {
            if l.hands.is_empty() {
                fail("rigid.hands", "name at least one hand config".into())?;
            }
            l.params.validate().map_err(|e| e.within("rigid.params"))?;
        }
        if let Some(d) = &self.mpm {
            if d.objects + d.ropes == 0 {
                fail("mpm", "ask for at least one body (objects or ropes)".into())?;
            }
            d.params.validate().map_err(|e| e.within("mpm.params"))?;
            if !(d.timeout_s > 0.0 && d.timeout_s.is_finite()) {
                fail("mpm.timeout_s", format!("must be a positive number of seconds, got {}", d.timeout_s))?;
            }
            let [lo, hi] = d.rope_radius;
            if !(lo > 0.0 && hi >= lo && 4.0 * hi < d.rope_length && d.rope_length < 0.8) {
                fail(
                    "mpm",
                    format!(
                        "need 0 < rope_radius[0] <= rope_radius[1] < rope_length / 4 and rope_length < 0.8 (got {:?}, {})",
                        d.rope_radius, d.rope_length
                    ),
                )?;
            }
        }
        if let Some(c) = &self.cloth {
            if c.glob.is_none() && c.files.is_empty() && (c.outlines.is_empty() || c.per_outline == 0) {
                fail("cloth", "name garments: `glob`, `files`, or `outlines` with per_outline >= 1".into())?;
            }
            c.params.validate().map_err(|e| e.within("cloth.params"))?;
            if !(c.timeout_s > 0.0 && c.timeout_s.is_finite()) {
                fail("cloth.timeout_s", format!("must be a positive number of seconds, got {}", c.timeout_s))?;
            }
            if !(c.spacing > 0.0 && c.spacing.is_finite() && c.garment.size > 0.0 && c.garment.max_vertices >= 16) {
                fail(
                    "cloth",
                    format!(
                        "need spacing > 0, garment.size > 0 and garment.max_vertices >= 16 (got {}, {}, {})",
                        c.spacing, c.garment.size, c.garment.max_vertices
                    ),
                )?;
            }
            if c.garment.size / c.spacing > 200.0 {
                fail("cloth.spacing", format!("{} du on a {} du garment makes far over the vertex budget", c.spacing, c.garment.size))?;
            }
        }
        Ok(())
    }

    /// Hash of everything that shapes the output (the canonical JSON of the parsed recipe).
    pub fn hash(&self) -> String {
        let json = serde_json::to_vec(self).expect("recipes serialize");
        hex::encode(Sha256::digest(json))
    }
}

/// The default chunk compression, which the recipe hash leaves out.
fn is_lz4(c: &contactforge_shards::ChunkCompression) -> bool {
    *c == contactforge_shards::ChunkCompression::Lz4
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_compression_defaults_to_lz4_outside_the_hash() {
        let plain = Recipe::parse("name='x'\n[[sources]]\nprocedural={count=2}\n").unwrap();
        let lz4 = Recipe::parse("name='x'\nshard_compression='lz4'\n[[sources]]\nprocedural={count=2}\n").unwrap();
        let none = Recipe::parse("name='x'\nshard_compression='none'\n[[sources]]\nprocedural={count=2}\n").unwrap();
        assert_eq!(plain.shard_compression, contactforge_shards::ChunkCompression::Lz4);
        assert_eq!(plain.hash(), lz4.hash());
        assert_eq!(none.shard_compression, contactforge_shards::ChunkCompression::None);
        assert_ne!(plain.hash(), none.hash());
        let bad = Recipe::parse("name='x'\nshard_compression='zstd'\n[[sources]]\nprocedural={count=2}\n").unwrap_err();
        assert!(format!("{bad:#}").contains("shard_compression"), "{bad:#}");
    }

    #[test]
    fn first_section_names_read_the_same_and_hash_the_same() {
        let now = "name='x'\n[[sources]]\nprocedural={count=2}\n[rigid]\nhands=['h.toml']\n[mpm]\nropes=1\n";
        let first = "name='x'\n[[sources]]\nprocedural={count=2}\n[labels]\nhands=['h.toml']\n[deformables]\nropes=1\n";
        let (now, first) = (Recipe::parse(now).unwrap(), Recipe::parse(first).unwrap());
        assert!(now.rigid.is_some() && now.mpm.is_some());
        assert_eq!(now.hash(), first.hash());
        // The canonical form keeps the first names, which the recipe hashes of v1 shards cover.
        let json = serde_json::to_value(&now).unwrap();
        assert!(json.get("labels").is_some() && json.get("deformables").is_some(), "{json}");
    }

    #[test]
    fn every_bad_value_is_refused_with_its_key() {
        let base = "name='x'\n[[sources]]\nprocedural={count=2}\n";
        let cases = [
            ("[remesh]\nsimplify_tolerance=0\n", "remesh.simplify_tolerance"),
            ("[remesh]\nsimplify_tolerance=-1\n", "remesh.simplify_tolerance"),
            ("[remesh]\noffset_cells=nan\n", "remesh.offset_cells"),
            ("[remesh]\nface_budget=10\n", "remesh.face_budget"),
            ("[remesh]\nfill_holes_up_to=-0.1\n", "remesh.fill_holes_up_to"),
            ("[remesh]\nfill_holes_up_to=0.6\n", "remesh.fill_holes_up_to"),
            ("[remesh]\nfill_holes_up_to=nan\n", "remesh.fill_holes_up_to"),
            ("[cloud]\nregions=5000\n", "cloud.regions"),
            ("[cloud]\ninward_step_m=-1\n", "cloud.inward_step_m"),
            ("[cloud]\ninward_step_m=nan\n", "cloud.inward_step_m"),
            ("[cloud]\npoints=0\n", "cloud.points"),
            ("[objects]\ntimeout_s=inf\n", "objects.timeout_s"),
            ("[mpm]\nropes=1\ntimeout_s=0\n", "mpm.timeout_s"),
            ("[cloth]\noutlines=['rectangle']\ntimeout_s=nan\n", "cloth.timeout_s"),
            ("[objects]\ndensity=nan\n", "objects.density"),
            ("[objects]\nmin_volume=nan\n", "objects.min_volume"),
            ("[objects]\nmin_thickness=-0.1\n", "objects.min_thickness"),
            ("[scales]\nmax=inf\n", "scales"),
            ("[scales]\nvalues=[0.1, nan]\n", "scales.values"),
            ("[rigid]\nhands=['h.toml']\n[rigid.params]\ndt=0\n", "rigid.params.dt"),
            ("[rigid]\nhands=['h.toml']\n[rigid.params]\nreach=inf\n", "rigid.params.reach"),
            ("[rigid]\nhands=['h.toml']\n[rigid.params.ik]\ntolerance=nan\n", "rigid.params.ik.tolerance"),
            ("[mpm]\nropes=1\n[mpm.params]\nhorizon=inf\n", "mpm.params.horizon"),
            ("[mpm]\nropes=1\n[mpm.params]\nmax_dt=0\n", "mpm.params.max_dt"),
            ("[cloth]\noutlines=['tshirt']\n[cloth.params]\nsettle_time=inf\n", "cloth.params.settle_time"),
            ("[cloth]\noutlines=['tshirt']\n[cloth.params]\nsettle_damping=nan\n", "cloth.params.settle_damping"),
            ("[cloth]\noutlines=['tshirt']\n[cloth.params]\nsettle_damping=-3\n", "cloth.params.settle_damping"),
            ("[cloth]\noutlines=['tshirt']\nspacing=inf\n", "cloth"),
        ];
        for (section, key) in cases {
            let err = Recipe::parse(&format!("{base}{section}")).expect_err(section);
            assert!(format!("{err:#}").contains(&format!("at `{key}`")), "{section}: {err:#}");
        }
    }

    #[test]
    fn any_non_empty_set_of_parts_is_a_recipe() {
        // Garments alone, ropes alone: no object needed.
        assert!(Recipe::parse("name='x'\n[cloth]\noutlines=['tshirt']\n").is_ok());
        assert!(Recipe::parse("name='x'\n[mpm]\nropes=2\n").is_ok());
        let err = Recipe::parse("name='x'\n").unwrap_err();
        assert!(format!("{err:#}").contains("at `sources`"), "{err:#}");
    }

    #[test]
    fn unknown_keys_name_their_path() {
        let err = Recipe::parse("name='x'\n[[sources]]\nprocedural={count=2}\n[remesh]\nresolutin=3\n").unwrap_err();
        let text = format!("{err:#}");
        assert!(text.contains("remesh") && text.contains("resolutin"), "{text}");
    }

    #[test]
    fn bad_values_name_their_key() {
        let err = Recipe::parse("name='x'\n[[sources]]\nprocedural={count=2}\n[scales]\nmin=0.5\nmax=0.1\n").unwrap_err();
        assert!(format!("{err:#}").contains("at `scales`"), "{err:#}");
        let err = Recipe::parse("name='x'\n[[sources]]\nglob='*.obj'\nfiles=['a.obj']\n").unwrap_err();
        assert!(format!("{err:#}").contains("sources[0]"), "{err:#}");
        // Stage parameters check themselves; the recipe puts their section in front of the key.
        let err = Recipe::parse("name='x'\n[[sources]]\nprocedural={count=2}\n[mpm]\nropes=1\n[mpm.params]\ngrid=8\n").unwrap_err();
        assert!(format!("{err:#}").contains("at `mpm.params.grid`: must be a multiple of"), "{err:#}");
        let err = Recipe::parse(
            "name='x'\n[[sources]]\nprocedural={count=2}\n[labels]\nhands=['h.toml']\n[labels.params]\nfriction=[0.9, 0.2]\n",
        )
        .unwrap_err();
        assert!(format!("{err:#}").contains("at `rigid.params.friction`: must be an increasing range"), "{err:#}");
    }
}
