//! Atomic writes: a temp file beside the target, flushed and synced, then renamed over it, so a reader
//! sees the old file or the new one and never half of one.
//!
//! A process killed between the two leaves its temp file. Temp files are named
//! `.<target name>.<pid>.<random>.tmp`, so the next write of the same target removes those of
//! processes that no longer run. Writing to a symbolic link writes the file it points to and keeps
//! the link.

use super::IoError;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Write `bytes` to `path` atomically (see the module doc).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let target = through_links(path);
    let (dir, name) = dir_and_name(&target);
    sweep_stale(dir, &name);
    let mut tmp = tempfile::Builder::new()
        .prefix(&temp_prefix(&name))
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|e| IoError::io(path, e))?;
    tmp.write_all(bytes).map_err(|e| IoError::io(path, e))?;
    // Temp files are created private (0600); an export should get the permissions a plain write would:
    // the existing file's, or the usual 0644.
    let perms = std::fs::metadata(&target)
        .map(|m| m.permissions())
        .unwrap_or_else(|_| default_permissions());
    tmp.as_file()
        .set_permissions(perms)
        .map_err(|e| IoError::io(path, e))?;
    tmp.as_file().sync_all().map_err(|e| IoError::io(path, e))?;
    tmp.persist(&target)
        .map_err(|e| IoError::io(path, e.error))?;
    Ok(())
}

/// Whether [`write_atomic`] could write `path`, checked before any long work: it is not a folder,
/// its folder exists, and a file can be created there.
pub fn check_writable(path: &Path) -> Result<(), IoError> {
    let target = through_links(path);
    if target.is_dir() {
        return Err(IoError::invalid(path, "is a folder, not a file name"));
    }
    let (dir, name) = dir_and_name(&target);
    if !dir.is_dir() {
        return Err(IoError::invalid(
            path,
            format!("the folder {} does not exist", dir.display()),
        ));
    }
    tempfile::Builder::new()
        .prefix(&temp_prefix(&name))
        .suffix(".tmp")
        .tempfile_in(dir)
        .map(drop)
        .map_err(|e| IoError::io(path, e))
}

/// The file a chain of symbolic links ends at (a dangling link's target; `path` itself otherwise).
fn through_links(path: &Path) -> PathBuf {
    let mut p = path.to_path_buf();
    for _ in 0..32 {
        match std::fs::read_link(&p) {
            Ok(to) => {
                p = match p.parent() {
                    Some(d) if to.is_relative() => d.join(to),
                    _ => to,
                }
            }
            Err(_) => break,
        }
    }
    p
}

fn dir_and_name(path: &Path) -> (&Path, String) {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    (dir, name)
}

fn temp_prefix(name: &str) -> String {
    format!(".{name}.{}.", std::process::id())
}

/// Removes the temp files of earlier writes of `name` in `dir` whose process is gone. Best effort: a
/// file that cannot be read or removed is left.
fn sweep_stale(dir: &Path, name: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let prefix = format!(".{name}.");
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(rest) = file
            .to_str()
            .and_then(|f| f.strip_prefix(&prefix))
            .filter(|r| r.ends_with(".tmp"))
        else {
            continue;
        };
        let Some(pid) = rest.split('.').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !process_alive(pid) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(target_os = "linux")]
fn process_alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Without /proc there is no cheap check: treat every other process as alive (nothing is swept).
#[cfg(not(target_os = "linux"))]
fn process_alive(_pid: u32) -> bool {
    true
}

#[cfg(unix)]
fn default_permissions() -> std::fs::Permissions {
    use std::os::unix::fs::PermissionsExt;
    std::fs::Permissions::from_mode(0o644)
}

#[cfg(not(unix))]
fn default_permissions() -> std::fs::Permissions {
    tempfile::tempfile()
        .and_then(|f| f.metadata())
        .map(|m| m.permissions())
        .expect("a temp file")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_temp_files_of_dead_processes_are_swept_and_live_ones_kept() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("out.bvh");
        // pid 0 is never a user process; our own pid is alive.
        let dead = d.path().join(".out.bvh.4000000000.abc.tmp");
        let dead2 = d.path().join(".out.bvh.0.abc.tmp");
        let live = d
            .path()
            .join(format!(".out.bvh.{}.xyz.tmp", std::process::id()));
        let other = d.path().join(".other.bvh.0.abc.tmp");
        for f in [&dead, &dead2, &live, &other] {
            std::fs::write(f, b"x").unwrap();
        }
        write_atomic(&target, b"new").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        #[cfg(target_os = "linux")]
        assert!(!dead.exists() && !dead2.exists(), "stale temp files left");
        assert!(live.exists(), "a running process's temp file was removed");
        assert!(other.exists(), "another target's temp file was removed");
    }

    #[cfg(unix)]
    #[test]
    fn writing_to_a_link_writes_its_target_and_keeps_the_link() {
        let d = tempfile::tempdir().unwrap();
        let real = d.path().join("real.bvh");
        std::fs::write(&real, b"old").unwrap();
        let link = d.path().join("link.bvh");
        std::os::unix::fs::symlink("real.bvh", &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
    }

    #[test]
    fn unwritable_targets_are_found_before_any_work() {
        let d = tempfile::tempdir().unwrap();
        let e = check_writable(d.path()).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        let e = check_writable(&d.path().join("missing/out.bvh"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not exist"), "{e}");
        check_writable(&d.path().join("out.bvh")).unwrap();
        assert_eq!(
            std::fs::read_dir(d.path()).unwrap().count(),
            0,
            "left a file"
        );
    }
}
