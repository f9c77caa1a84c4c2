//! contactforge's pipeline: recipes and inputs, the run (stage graph per item, cache, resume,
//! parallelism, shards), tools over finished shards, and benchmarks. The `contactforge` binary
//! (`main.rs`) is its command line.

pub mod bench;
pub mod input;
pub mod kinds;
pub mod measure;
pub mod run;
pub mod rundir;
pub mod tools;

#[cfg(test)]
mod layering {
    use std::path::Path;

    fn sources(dir: &Path, out: &mut Vec<(String, String)>) {
        for entry in std::fs::read_dir(dir).unwrap().map(Result::unwrap) {
            let path = entry.path();
            if path.is_dir() {
                sources(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let name = path.strip_prefix(env!("CARGO_MANIFEST_DIR")).unwrap().to_string_lossy().into_owned();
                out.push((name, std::fs::read_to_string(&path).unwrap()));
            }
        }
    }

    /// Benchmarks sit on top: the run, inputs and tools never import from them (main.rs, the
    /// command line, dispatches to them).
    #[test]
    fn nothing_outside_bench_imports_from_a_bench() {
        let mut files = Vec::new();
        sources(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), &mut files);
        assert!(files.len() > 20, "found only {} source files", files.len());
        for (name, text) in &files {
            if name.starts_with("src/bench/") || name == "src/main.rs" || name == "src/lib.rs" {
                continue;
            }
            assert!(!text.contains("crate::bench"), "{name} imports from bench/");
        }
    }

    /// The tool modules a file imports (`use crate::tools::x` or `use crate::tools::{x, y}`).
    fn tool_imports(text: &str) -> Vec<String> {
        let mut out = Vec::new();
        for line in text.lines().map(str::trim).filter(|l| l.starts_with("use crate::tools::")) {
            let rest = &line["use crate::tools::".len()..];
            let names = match rest.strip_prefix('{') {
                Some(group) => group.split('}').next().unwrap_or("").to_string(),
                None => rest.split([':', ';']).next().unwrap_or("").to_string(),
            };
            out.extend(names.split(',').map(|n| n.trim().split("::").next().unwrap_or("").to_string()).filter(|n| !n.is_empty()));
        }
        out
    }

    /// Tools read finished shards and stand side by side: each uses the drawing helpers
    /// (`render`, `svg`), and only `report`, which is made of the others, uses `inspect`
    /// (pictures) and `validate` (its re-validated sample).
    #[test]
    fn tools_import_only_helpers_and_report_composes_the_others() {
        let mut files = Vec::new();
        sources(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), &mut files);
        assert_eq!(tool_imports("use crate::tools::{inspect, render};"), ["inspect", "render"]);
        for (name, text) in &files {
            for module in tool_imports(text) {
                let helper = ["render", "svg"].contains(&module.as_str());
                let composed = name == "src/tools/report.rs" && ["inspect", "validate"].contains(&module.as_str());
                let cli = name == "src/main.rs";
                assert!(helper || composed || cli, "{name} imports tools::{module}");
            }
        }
    }
}
