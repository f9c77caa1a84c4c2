//! Expanding a recipe's sources into the sorted list of objects a run works on.

use crate::recipe::Recipe;
use contactforge_stages::articulated::{self, ArticulatedShape};
use contactforge_stages::procedural::{self, Shape};
use contactforge_stages::seed;
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Clone, Debug)]
pub enum Origin {
    File(PathBuf),
    Procedural(Shape),
    Articulated(ArticulatedShape),
    ArticulatedUrdf(PathBuf),
}

#[derive(Clone, Debug)]
pub struct ObjectSpec {
    /// Stable id: the file stem (made unique with its parent folder when needed) or the
    /// procedural name. Seeds and, later, splits derive from it.
    pub id: String,
    /// What users read: the path as resolved from the recipe, or `procedural:<name>`.
    pub source: String,
    pub origin: Origin,
}

pub fn expand(recipe: &Recipe) -> anyhow::Result<Vec<ObjectSpec>> {
    let mut files: Vec<PathBuf> = Vec::new();
    let mut specs = Vec::new();
    let mut articulated_sources = 0;
    for (i, s) in recipe.sources.iter().enumerate() {
        if let Some(p) = &s.articulated {
            let family_seed = seed::derive(recipe.seed, &["articulated", &i.to_string()]);
            articulated_sources += 1;
            for k in 0..p.count {
                let mut rng = seed::rng(seed::derive(family_seed, &[&k.to_string()]));
                let (name, shape) = articulated::family_member(k, &mut rng);
                let name = if articulated_sources == 1 { name } else { format!("s{i}-{name}") };
                specs.push(ObjectSpec { id: name.clone(), source: format!("articulated:{name}"), origin: Origin::Articulated(shape) });
            }
        }
        if let Some(pattern) = &s.glob {
            let full = recipe.base_dir.join(pattern);
            let matches = glob::glob(&full.to_string_lossy())
                .map_err(|e| anyhow::anyhow!("at `sources[{i}].glob`: bad pattern {pattern:?}: {e}"))?;
            let mut found: Vec<PathBuf> = matches.filter_map(Result::ok).filter(|p| p.is_file()).collect();
            found.sort();
            files.extend(found);
        }
        if let Some(list) = &s.urdf {
            for f in list {
                let path = recipe.base_dir.join(f);
                let id = format!("{}", stem(&path));
                specs.push(ObjectSpec { id, source: path.to_string_lossy().into_owned(), origin: Origin::ArticulatedUrdf(path) });
            }
        }
        if let Some(list) = &s.files {
            files.extend(list.iter().map(|f| recipe.base_dir.join(f)));
        }
        if let Some(p) = &s.procedural {
            let family_seed = seed::derive(recipe.seed, &["procedural", &i.to_string()]);
            for k in 0..p.count {
                let mut rng = seed::rng(seed::derive(family_seed, &[&k.to_string()]));
                let (name, shape) = procedural::family_member(k, &mut rng);
                let name = if i == 0 { name } else { format!("s{i}-{name}") };
                specs.push(ObjectSpec { id: name.clone(), source: format!("procedural:{name}"), origin: Origin::Procedural(shape) });
            }
        }
    }
    files.dedup();
    // File stems collide across folders: qualify those with their parent folder name.
    let mut stems: BTreeMap<String, usize> = BTreeMap::new();
    for f in &files {
        *stems.entry(stem(f)).or_default() += 1;
    }
    for f in files {
        let s = stem(&f);
        let id = if stems[&s] > 1 {
            let parent = f.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            format!("{parent}-{s}")
        } else {
            s
        };
        specs.push(ObjectSpec { id, source: f.to_string_lossy().into_owned(), origin: Origin::File(f) });
    }
    specs.sort_by(|a, b| a.id.cmp(&b.id));
    for w in specs.windows(2) {
        anyhow::ensure!(w[0].id != w[1].id, "two sources give the object id {:?}: {} and {}", w[0].id, w[0].source, w[1].source);
    }
    Ok(specs)
}

fn stem(p: &std::path::Path) -> String {
    let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    // Keep the extension: bunny.obj and bunny.stl are different objects.
    name.replace('.', "_")
}
