//! Exclusive output directories: one writer per dataset, run or report directory.
//!
//! The lock is an advisory `flock` on `<dir>/.lock` (std's [`std::fs::File::try_lock`]),
//! which the kernel releases when the holder exits in any way, so a lock left by a dead
//! process never blocks. The file records the holder's pid for the error message of the
//! next writer. Readers do not lock: they only ever see complete files (every file is
//! written through [`crate::atomic`]).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use crate::{DataError, Result};

/// Name of the lock file inside a locked directory.
pub const LOCK_FILE: &str = ".lock";

/// A held directory lock; dropping it releases the lock.
#[derive(Debug)]
pub struct DirLock {
    dir: PathBuf,
    _file: File,
}

impl DirLock {
    /// Creates `dir` if needed and takes its lock, or fails at once with
    /// [`DataError::Locked`] naming the directory and the holder's pid.
    pub fn acquire(dir: &Path) -> Result<DirLock> {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| DataError::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                return Err(DataError::Locked {
                    path: dir.to_path_buf(),
                    pid: text.trim().parse().ok(),
                });
            }
            Err(TryLockError::Error(e)) => return Err(DataError::io(&path, e)),
        }
        let mut record = || -> std::io::Result<()> {
            file.set_len(0)?;
            file.rewind()?;
            writeln!(file, "{}", std::process::id())?;
            file.sync_all()
        };
        record().map_err(|e| DataError::io(&path, e))?;
        Ok(DirLock {
            dir: dir.to_path_buf(),
            _file: file,
        })
    }

    /// The locked directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_and_a_released_one_is_free() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path().join("out");
        let held = DirLock::acquire(&dir).unwrap();
        match DirLock::acquire(&dir) {
            Err(DataError::Locked { path, pid }) => {
                assert_eq!(path, dir);
                assert_eq!(pid, Some(std::process::id()));
            }
            other => panic!("expected Locked, got {other:?}"),
        }
        drop(held);
        DirLock::acquire(&dir).unwrap();
    }
}
