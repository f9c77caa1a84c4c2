//! Atomic file writes and the run-directory lock.

use anyhow::Context;
use std::fs::File;
use std::io::Write;
use std::path::Path;

/// Write to a sibling temporary file, fsync it, then rename over `path`: readers see either the
/// old file or the whole new one, never a torn write, even after kill -9.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}-{:?}", std::process::id(), std::thread::current().id()));
    let tmp = path.with_file_name(name);
    let mut f = File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    f.write_all(bytes)?;
    f.sync_all()?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot rename into {}", path.display()))?;
    Ok(())
}

/// An exclusive lock on a run directory, held for the life of the value. The OS drops it when
/// the process dies, so a killed run never leaves a stale lock behind.
pub struct RunLock {
    _file: File,
    _slice: Option<File>,
}

impl RunLock {
    /// The whole directory, for a run that writes every shard (and `run.json`).
    pub fn acquire(run_dir: &Path) -> anyhow::Result<RunLock> {
        let file = Self::open(run_dir, ".lock")?;
        match file.try_lock() {
            Ok(()) => Ok(RunLock { _file: file, _slice: None }),
            Err(std::fs::TryLockError::WouldBlock) => anyhow::bail!(
                "another contactforge run is using {} (lock {} is held); wait for it or choose another --out",
                run_dir.display(),
                run_dir.join(".lock").display()
            ),
            Err(std::fs::TryLockError::Error(e)) => Err(e).with_context(|| format!("cannot lock {}", run_dir.join(".lock").display())),
        }
    }

    /// One worker's slice (`--shard i/n`): the directory lock is shared with the other workers
    /// (a whole run still excludes them all) and the slice's own lock is exclusive, so the
    /// same slice never runs twice at once.
    pub fn acquire_slice(run_dir: &Path, slice: &str) -> anyhow::Result<RunLock> {
        let file = Self::open(run_dir, ".lock")?;
        match file.try_lock_shared() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                anyhow::bail!("a whole contactforge run is using {}; wait for it or choose another --out", run_dir.display())
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock {}", run_dir.join(".lock").display()))
            }
        }
        let name = format!(".lock-shard-{}", slice.replace('/', "-of-"));
        let own = Self::open(run_dir, &name)?;
        match own.try_lock() {
            Ok(()) => Ok(RunLock { _file: file, _slice: Some(own) }),
            Err(std::fs::TryLockError::WouldBlock) => {
                anyhow::bail!("another worker is already running --shard {slice} in {}", run_dir.display())
            }
            Err(std::fs::TryLockError::Error(e)) => Err(e).with_context(|| format!("cannot lock {}", run_dir.join(&name).display())),
        }
    }

    fn open(run_dir: &Path, name: &str) -> anyhow::Result<File> {
        std::fs::create_dir_all(run_dir).with_context(|| format!("cannot create {}", run_dir.display()))?;
        let path = run_dir.join(name);
        File::options().create(true).truncate(false).write(true).open(&path).with_context(|| format!("cannot open {}", path.display()))
    }
}
