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

pub fn decompose_with_timeout(mesh: &TriMesh, params: &CoacdParams, library: &Path, timeout_s: f64) -> anyhow::Result<Vec<TriMesh>> {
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
            anyhow::bail!("timed out after {timeout_s:.0} s (objects.timeout_s)");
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
        anyhow::bail!("worker failed ({status}): {}", err.lines().last().unwrap_or("no message"));
    }
    serde_json::from_slice(&out).context("worker output is not valid")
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
