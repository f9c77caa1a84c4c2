//! Expanding a recipe's sources into the sorted list of objects a run works on.

use crate::input::recipe::Recipe;
use contactforge_stages::articulated::{self, ArticulatedShape};
use contactforge_stages::procedural::{self, Shape};
use contactforge_stages::seed;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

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
    /// What users read and shards store: the file's path relative to the recipe's folder (as the
    /// recipe wrote it, never where the run started), or `procedural:<name>`.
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
            let matches =
                glob::glob(&full.to_string_lossy()).map_err(|e| anyhow::anyhow!("at `sources[{i}].glob`: bad pattern {pattern:?}: {e}"))?;
            let mut found: Vec<PathBuf> = matches.filter_map(Result::ok).filter(|p| p.is_file()).collect();
            found.sort();
            files.extend(found);
        }
        if let Some(list) = &s.urdf {
            for f in list {
                let path = recipe.base_dir.join(f);
                let id = stem(&path);
                specs.push(ObjectSpec { id, source: recipe_relative(recipe, &path), origin: Origin::ArticulatedUrdf(path) });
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
        let source = recipe_relative(recipe, &f);
        let id = if stems[&s] > 1 {
            // The parent as the recipe sees it, so the id is the same wherever the run starts.
            let parent = Path::new(&source)
                .parent()
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "root".into());
            format!("{parent}-{s}")
        } else {
            s
        };
        specs.push(ObjectSpec { id, source, origin: Origin::File(f) });
    }
    specs.sort_by(|a, b| a.id.cmp(&b.id));
    for w in specs.windows(2) {
        anyhow::ensure!(w[0].id != w[1].id, "two sources give the object id {:?}: {} and {}", w[0].id, w[0].source, w[1].source);
    }
    Ok(specs)
}

/// `path` (the recipe's folder joined with what the recipe wrote) as the recipe wrote it: relative
/// to the recipe's folder, with `.` and `dir/..` folded away. Shards store this, so they do not
/// depend on the working directory or on where the checkout lives. A path the recipe wrote as
/// absolute stays absolute.
pub fn recipe_relative(recipe: &Recipe, path: &Path) -> String {
    let rel = path.strip_prefix(&recipe.base_dir).unwrap_or(path);
    lexically_normal(rel).to_string_lossy().into_owned()
}

/// `a/./b/../c` as `a/c`, without touching the file system (a `..` that climbs above the start
/// is kept).
pub fn lexically_normal(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.components().next_back(), Some(Component::Normal(_))) => {
                out.pop();
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

fn stem(p: &Path) -> String {
    let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    // Keep the extension: bunny.obj and bunny.stl are different objects.
    name.replace('.', "_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_are_stored_as_the_recipe_wrote_them() {
        let mut recipe = Recipe::parse("name='x'\n[[sources]]\nfiles=['meshes/a.obj', './b/../c.stl']\n").unwrap();
        for base in ["", "manifests", "/somewhere/else/manifests", "../up/manifests"] {
            recipe.base_dir = PathBuf::from(base);
            let specs = expand(&recipe).unwrap();
            let sources: Vec<&str> = specs.iter().map(|s| s.source.as_str()).collect();
            assert_eq!(sources, ["meshes/a.obj", "c.stl"], "recipe folder {base:?}");
        }
        assert_eq!(lexically_normal(Path::new("../a/./b/../c")), PathBuf::from("../a/c"));
    }
}
