//! Crash-safe file writes: write to a temporary sibling, flush to disk, then rename, so a
//! reader (or a resumed run) sees either the old complete file or the new complete file.
//! A failed write (a full disk, say) removes its temporary file and names the file it was
//! writing. Files are created with the process umask (0644 under the usual 022).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::{DataError, Result};

/// The temporary sibling used while `path` is being written.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}", std::process::id()));
    path.with_file_name(name)
}

/// Whether `name` is a temporary sibling written by [`write_atomic`] (of any process).
pub fn is_temp_name(name: &str) -> bool {
    name.rsplit_once(".tmp-")
        .is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// Writes `bytes` to `path` atomically. On failure nothing is left behind but the previous
/// version of `path` (if any), and the error names `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_path(path);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DataError::io(path, e)
    })
}

/// Removes the temporary siblings [`write_atomic`] left in `dir` (a process killed while
/// writing). Only call it while holding the directory's [`crate::lock::DirLock`].
pub fn remove_stale_temps(dir: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries.filter_map(|e| e.ok()) {
        if e.file_name().to_str().is_some_and(is_temp_name) {
            let p = e.path();
            std::fs::remove_file(&p).map_err(|err| DataError::io(&p, err))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_recognised() {
        assert!(is_temp_name("model.safetensors.tmp-123"));
        assert!(!is_temp_name("model.safetensors"));
        assert!(!is_temp_name("x.tmp-"));
        assert!(!is_temp_name("x.tmp-12a"));
        let p = temp_path(Path::new("/d/state.json"));
        assert!(is_temp_name(p.file_name().unwrap().to_str().unwrap()));
    }

    #[test]
    fn a_failed_write_names_the_file_and_leaves_no_temporary() {
        let t = tempfile::tempdir().unwrap();
        // Renaming a file onto a non-empty directory fails after the temporary is written.
        let target = t.path().join("busy");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("x"), b"x").unwrap();
        let err = write_atomic(&target, b"data").unwrap_err().to_string();
        assert!(err.contains("busy"), "{err}");
        let names: Vec<_> = std::fs::read_dir(t.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["busy"], "no temporary left behind");
    }
}
