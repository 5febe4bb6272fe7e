//! Project files: the JSON format of DESIGN.md "Files and commands", plus optional fields (clip ids,
//! strength, more text tracks, lane flags, loop, fps) with serde defaults, so contract files load and
//! contract readers can ignore what they do not know.
//!
//! Style clip paths are written relative to the project file and kept relative in the loaded document,
//! whose project dir is the file's directory. A broken file gives a [`ProjectError`] naming the file and
//! the problem (with line and column for JSON errors), never a panic.

mod file;
mod journal;
mod take;

use file::{absolute, from_file, to_file, FileProject, FileRecovery, Refs};
pub use journal::Journal;
use std::path::{Path, PathBuf};
pub use take::{fingerprint, load_take, save_take, take_path, SavedTake};

use serde::{Deserialize, Serialize};

use super::document::{ClipId, StyleClip, StyleTrack, TextClip, TextTrack, Timeline};
use super::paths::relative_to;
use super::{BodyPart, MAX_FRAMES, MAX_STRENGTH, MIN_CLIP_FRAMES};
use crate::inference::SamplerSettings;
use crate::io::IoError;
use crate::motion::FPS;

/// The only format version this build reads and writes.
pub const VERSION: i64 = 1;

#[derive(Debug, thiserror::Error)]
pub enum ProjectError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}:{line}:{column}: {message}", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    #[error(transparent)]
    Write(#[from] IoError),
}

fn parse(text: &str, path: &Path) -> Result<FileProject, ProjectError> {
    // Windows editors often save UTF-8 with a byte-order mark; JSON itself has none.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    serde_json::from_str(text).map_err(|e| ProjectError::Json {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    })
}

fn read(path: &Path) -> Result<String, ProjectError> {
    std::fs::read_to_string(path).map_err(|source| ProjectError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn invalid(path: &Path) -> impl FnOnce(String) -> ProjectError + '_ {
    move |message| ProjectError::Invalid {
        path: path.to_path_buf(),
        message,
    }
}

/// The project directory of a project file: its absolute parent.
pub fn project_dir_of(path: &Path) -> PathBuf {
    let abs = absolute(path);
    abs.parent().map(Path::to_path_buf).unwrap_or(abs)
}

/// Load a project. References stay as written (relative), and the document's project dir is the
/// file's directory, so [`Timeline::resolve_reference`] finds the clips.
pub fn load(path: &Path) -> Result<Timeline, ProjectError> {
    let text = read(path)?;
    from_json(&text, path)
}

/// Parse project JSON; `path` names the file in errors and gives the project dir.
pub fn from_json(text: &str, path: &Path) -> Result<Timeline, ProjectError> {
    let f = parse(text, path)?;
    from_file(f, Some(project_dir_of(path))).map_err(invalid(path))
}

/// The JSON that [`save`] writes to `path` (references made relative to its directory).
pub fn to_json(tl: &Timeline, path: &Path) -> String {
    let dir = project_dir_of(path);
    let f = to_file(tl, Refs::RelativeTo(&dir));
    let mut s = serde_json::to_string_pretty(&f).expect("project serializes");
    s.push('\n');
    s
}

/// Save atomically. References are written relative to the file's directory. After a "Save As" into
/// another directory, call [`super::Editor::relocate`] with [`project_dir_of`] the file, so the
/// document's references match the file's.
pub fn save(path: &Path, tl: &Timeline) -> Result<(), ProjectError> {
    crate::io::write_atomic(path, to_json(tl, path).as_bytes())?;
    Ok(())
}

/// A document brought back from a recovery file.
#[derive(Clone, Debug)]
pub struct Recovered {
    pub timeline: Timeline,
    /// The project file it was autosaved from, if it had one.
    pub project: Option<PathBuf>,
}

/// The per-user recovery file the app autosaves to: `$XDG_STATE_HOME/flexmogen/recovery.json`
/// (`~/.local/state/...`), `%LOCALAPPDATA%\flexmogen\recovery.json` on Windows, else the temp dir.
pub fn recovery_path() -> PathBuf {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let base = env("XDG_STATE_HOME")
        .or_else(|| env("LOCALAPPDATA"))
        .or_else(|| env("HOME").map(|h| h.join(".local").join("state")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("flexmogen").join("recovery.json")
}

fn recovery_file(tl: &Timeline, project: Option<&Path>) -> FileProject {
    let mut f = to_file(tl, Refs::Verbatim);
    f.recovery = Some(FileRecovery {
        project: project.map(absolute),
        project_dir: tl.project_dir.clone(),
    });
    f
}

/// One line of the recovery journal ([`Journal`]): the whole document as a recovery file holds it,
/// on one line.
pub fn recovery_line(tl: &Timeline, project: Option<&Path>) -> String {
    serde_json::to_string(&recovery_file(tl, project)).expect("project serializes")
}

/// Autosave `tl` to `path` (creating its directory). References are written as in the document, with
/// the project dir beside them, so the recovered document is the same document.
pub fn save_recovery_to(
    path: &Path,
    tl: &Timeline,
    project: Option<&Path>,
) -> Result<(), ProjectError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| ProjectError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let s = serde_json::to_string_pretty(&recovery_file(tl, project)).expect("project serializes");
    crate::io::write_atomic(path, s.as_bytes())?;
    Ok(())
}

/// Autosave to [`recovery_path`]; returns where it went.
pub fn save_recovery(tl: &Timeline, project: Option<&Path>) -> Result<PathBuf, ProjectError> {
    let p = recovery_path();
    save_recovery_to(&p, tl, project)?;
    Ok(p)
}

/// Read a recovery file; `Ok(None)` when there is none (the normal case after a clean exit).
pub fn load_recovery_from(path: &Path) -> Result<Option<Recovered>, ProjectError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(ProjectError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    // One document (a recovery file), or a journal of them, one per line, the newest last: a line
    // cut short by a crash mid-write falls back to the one before.
    let whole = parse(&text, path);
    let parsed = match whole {
        Ok(f) => Ok(f),
        Err(e) => text
            .lines()
            .rev()
            .filter(|l| !l.trim().is_empty())
            .find_map(|l| parse(l, path).ok())
            .ok_or(e),
    };
    let read = parsed.and_then(|mut f| {
        let rec = f.recovery.take().unwrap_or(FileRecovery {
            project: None,
            project_dir: None,
        });
        let timeline = from_file(f, rec.project_dir).map_err(invalid(path))?;
        Ok(Recovered {
            timeline,
            project: rec.project,
        })
    });
    match read {
        Ok(r) => Ok(Some(r)),
        // The user's only copy of unsaved work may be in there (a newer version's file, say): it is
        // moved aside, never left to be deleted by the next clean exit.
        Err(e) => Err(match set_aside(path) {
            Ok(kept) => ProjectError::Invalid {
                path: path.to_path_buf(),
                message: format!("cannot be restored ({e}); kept as {}", kept.display()),
            },
            Err(_) => e,
        }),
    }
}

/// Renames an unreadable recovery file to `<stem>.unreadable-<unix seconds>.json` beside it.
fn set_aside(path: &Path) -> Result<PathBuf, ProjectError> {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recovery".into());
    let kept = path.with_file_name(format!("{stem}.unreadable-{secs}.json"));
    std::fs::rename(path, &kept).map_err(|source| ProjectError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(kept)
}

pub fn load_recovery() -> Result<Option<Recovered>, ProjectError> {
    load_recovery_from(&recovery_path())
}

/// Remove a recovery file after a clean save or exit; a missing file is fine.
pub fn discard_recovery_at(path: &Path) -> Result<(), ProjectError> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(ProjectError::Io {
            path: path.to_path_buf(),
            source: e,
        }),
        _ => Ok(()),
    }
}

pub fn discard_recovery() -> Result<(), ProjectError> {
    discard_recovery_at(&recovery_path())
}
