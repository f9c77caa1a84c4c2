//! Benchmarks (`bench`, `bench-labels`, `bench-refine`, `bench-mpm`, `bench-cloth`) and `plan`:
//! they call the same stage functions a run calls and print numbers side by side with their
//! references.

pub mod cloth;
pub mod cloth_labels;
pub mod labels;
pub mod mpm;
pub mod mpm_labels;
pub mod objects;
pub mod plan;
pub mod refine;

/// Runs `scripts/<script>` with the project's Python on a JSON job file and parses the last
/// line it prints as JSON. The inner `Err` is why it could not measure (most often: its
/// comparison package is not installed), which benches print instead of failing.
pub fn reference_script(script: &str, job: &serde_json::Value) -> anyhow::Result<Result<serde_json::Value, String>> {
    let dir = std::env::temp_dir().join(format!("contactforge-{}-{}", script.trim_end_matches(".py"), std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let job_path = dir.join("job.json");
    std::fs::write(&job_path, serde_json::to_vec(job)?)?;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts").join(script);
    let python = crate::input::python::venv_python().ok_or_else(|| anyhow::anyhow!("no .venv python found (run scripts/setup.sh)"))?;
    let out = std::process::Command::new(python).arg(path).arg(&job_path).output()?;
    let _ = std::fs::remove_dir_all(&dir);
    if !out.status.success() {
        return Ok(Err(String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("failed").to_string()));
    }
    let last = out.stdout.rsplit(|&c| c == b'\n').find(|l| !l.is_empty()).unwrap_or(&[]);
    Ok(Ok(serde_json::from_slice(last)?))
}
