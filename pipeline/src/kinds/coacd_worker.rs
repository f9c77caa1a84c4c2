//! Convex decomposition in a child process, so a slow or crashing CoACD can be stopped at the
//! per-object timeout without taking the run down. The child is this same executable started
//! with the hidden `__decompose` subcommand: mesh JSON on stdin, pieces JSON on stdout.

use anyhow::Context;
use contactforge_stages::decompose::{decompose, CoacdParams};
use contactforge_stages::TriMesh;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Why a decomposition in the worker did not finish.
#[derive(Debug)]
pub enum WorkerError {
    /// It ran past the per-object limit and was killed.
    TimedOut(f64),
    /// The worker failed or could not run (the reason).
    Failed(anyhow::Error),
}

impl std::fmt::Display for WorkerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WorkerError::TimedOut(s) => write!(f, "timed out after {s:.0} s (objects.timeout_s)"),
            WorkerError::Failed(e) => write!(f, "{e:#}"),
        }
    }
}

impl std::error::Error for WorkerError {}

impl From<anyhow::Error> for WorkerError {
    fn from(e: anyhow::Error) -> WorkerError {
        WorkerError::Failed(e)
    }
}

impl From<std::io::Error> for WorkerError {
    fn from(e: std::io::Error) -> WorkerError {
        WorkerError::Failed(e.into())
    }
}

impl From<serde_json::Error> for WorkerError {
    fn from(e: serde_json::Error) -> WorkerError {
        WorkerError::Failed(e.into())
    }
}

/// Convex pieces of `mesh`, however CoACD fares: the recipe's settings first; after a failure
/// (a crash, an abort), once more with CoACD's manifold preprocessing forced on; after that,
/// or after a timeout (a second try would double the wait), the convex hull of each connected
/// piece. The note says which fallback was used.
pub fn decompose_robustly(mesh: &TriMesh, params: &CoacdParams, library: &Path, timeout_s: f64) -> (Vec<TriMesh>, Option<String>) {
    let first = match decompose_with_timeout(mesh, params, library, timeout_s) {
        Ok(pieces) => return (pieces, None),
        Err(e) => e,
    };
    let second = match &first {
        WorkerError::TimedOut(_) => None,
        WorkerError::Failed(_) => {
            let safer = CoacdParams { preprocess_mode: "on".into(), ..params.clone() };
            match decompose_with_timeout(mesh, &safer, library, timeout_s) {
                Ok(pieces) => {
                    return (pieces, Some(format!("CoACD failed ({first}); decomposed with its manifold preprocessing forced on")))
                }
                Err(e) => Some(e),
            }
        }
    };
    let pieces = contactforge_stages::decompose::hull_pieces(mesh);
    let why = match second {
        Some(again) => format!("CoACD failed ({first}), and again with preprocessing forced on ({again})"),
        None => format!("CoACD {first}"),
    };
    let note = format!("{why}; convex hull of each of its {} connected pieces instead", pieces.len());
    (pieces, Some(note))
}

pub fn decompose_with_timeout(mesh: &TriMesh, params: &CoacdParams, library: &Path, timeout_s: f64) -> Result<Vec<TriMesh>, WorkerError> {
    let exe = std::env::current_exe().context("cannot find the contactforge executable")?;
    let mut command = Command::new(exe);
    die_with_parent(&mut command);
    let mut child = command
        .arg("__decompose")
        .arg(library)
        .arg(serde_json::to_string(params)?)
        // One OpenMP thread: results must not depend on the machine, and the run already
        // spreads objects over the cores.
        .env("OMP_NUM_THREADS", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("cannot start the decomposition worker")?;
    let input = serde_json::to_vec(mesh)?;
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        stdout.read_to_end(&mut buf).map(|_| buf)
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if start.elapsed().as_secs_f64() > timeout_s {
            let _ = child.kill();
            let _ = child.wait();
            return Err(WorkerError::TimedOut(timeout_s));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let _ = writer.join();
    let out = reader.join().map_err(|_| anyhow::anyhow!("worker output thread panicked"))??;
    if !status.success() {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        return Err(anyhow::anyhow!("worker failed ({status}): {}", err.lines().last().unwrap_or("no message")).into());
    }
    Ok(serde_json::from_slice(&out).context("worker output is not valid")?)
}

/// The worker gets SIGKILL when the run that started it dies (a `kill -9` included), so no
/// orphaned CoACD keeps a core busy next to the resumed run's own worker.
fn die_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: the closure runs in the forked child before exec and calls only prctl, getppid
    // and _exit, which are async-signal-safe.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died between fork and prctl: then no signal would come.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
}

/// Body of the hidden `__decompose` subcommand.
pub fn serve(library: &Path, params_json: &str) -> anyhow::Result<()> {
    let params: CoacdParams = serde_json::from_str(params_json)?;
    let mut input = Vec::new();
    std::io::stdin().read_to_end(&mut input)?;
    let mesh: TriMesh = serde_json::from_slice(&input)?;
    let pieces = decompose(&mesh, &params, library)?;
    std::io::stdout().write_all(&serde_json::to_vec(&pieces)?)?;
    Ok(())
}
