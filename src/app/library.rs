//! The style library: the shipped reference clips plus user imports. Every entry is validated off the
//! UI thread by reading it with `io::bvh` and retargeting it onto the model skeleton with
//! `io::retarget`, the same path generation will take, so a clip that would fail later fails here,
//! with the file and the reason.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, Sender};

/// Drag-and-drop payload of a library entry (dropped on a style lane).
#[derive(Clone, Debug, PartialEq)]
pub struct StyleDrag {
    pub path: PathBuf,
    pub name: String,
}

#[derive(Clone, Debug, PartialEq)]
pub enum EntryState {
    Checking,
    /// Retargeted length in frames at the model's 30 fps.
    Ready {
        frames: usize,
    },
    Invalid(String),
}

#[derive(Clone, Debug, PartialEq)]
pub struct LibraryEntry {
    /// File stem ("elderly"), the label clips show.
    pub name: String,
    /// Absolute path.
    pub path: PathBuf,
    pub shipped: bool,
    pub state: EntryState,
}

/// Result of one background check.
pub struct Checked {
    pub path: PathBuf,
    pub result: Result<usize, String>,
    /// True for an import the user asked for (errors go to the status bar).
    pub user: bool,
}

pub struct StyleLibrary {
    pub entries: Vec<LibraryEntry>,
    pub selected: Option<usize>,
    tx: Sender<Checked>,
    rx: Receiver<Checked>,
}

/// Display name of a reference: its file stem.
pub fn style_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// Read and retarget one clip (runs on a worker thread).
pub fn validate(path: &Path) -> Result<usize, String> {
    // The window generation will read (a long capture's whole file is not needed to check it).
    let seconds = crate::inference::worker::REFERENCE_WINDOW_SECONDS;
    let clip = crate::io::bvh::read_file_window(path, seconds).map_err(|e| e.to_string())?;
    let r = crate::io::retarget::retarget(path, &clip.motion).map_err(|e| e.to_string())?;
    Ok(r.motion.num_frames())
}

impl StyleLibrary {
    pub fn new() -> Self {
        let (tx, rx) = mpsc::channel();
        StyleLibrary {
            entries: Vec::new(),
            selected: None,
            tx,
            rx,
        }
    }

    /// List `dir/*.bvh` and check each on a thread; `wake` is called when a check finishes.
    pub fn scan_shipped(&mut self, dir: PathBuf, wake: impl Fn() + Send + 'static) {
        let tx = self.tx.clone();
        std::thread::spawn(move || {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
                .map(|rd| {
                    rd.filter_map(|e| e.ok().map(|e| e.path()))
                        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")))
                        .collect()
                })
                .unwrap_or_default();
            files.sort();
            for path in files {
                let result = validate(&path);
                if tx
                    .send(Checked {
                        path,
                        result,
                        user: false,
                    })
                    .is_err()
                {
                    return;
                }
                wake();
            }
        });
    }

    /// Import a user clip: listed at once as "checking", validated on a thread. Returns the
    /// absolute path the entry (and the check's result) goes by.
    pub fn import(&mut self, path: PathBuf, wake: impl Fn() + Send + 'static) -> PathBuf {
        let path = std::path::absolute(&path).unwrap_or(path);
        if !self.entries.iter().any(|e| e.path == path) {
            self.entries.push(LibraryEntry {
                name: style_name(&path),
                path: path.clone(),
                shipped: false,
                state: EntryState::Checking,
            });
        }
        let tx = self.tx.clone();
        let checked = path.clone();
        std::thread::spawn(move || {
            let result = validate(&checked);
            let _ = tx.send(Checked {
                path: checked,
                result,
                user: true,
            });
            wake();
        });
        path
    }

    /// Apply finished checks; returns the user imports that finished, for status messages.
    pub fn poll(&mut self) -> Vec<(PathBuf, Result<usize, String>)> {
        let mut done = Vec::new();
        while let Ok(c) = self.rx.try_recv() {
            let state = match &c.result {
                Ok(frames) => EntryState::Ready { frames: *frames },
                Err(e) => EntryState::Invalid(e.clone()),
            };
            match self.entries.iter().position(|e| e.path == c.path) {
                // A failed import that this import listed goes away again: a bad file leaves the
                // library as it was (the status bar says why).
                Some(i)
                    if c.user
                        && c.result.is_err()
                        && self.entries[i].state == EntryState::Checking =>
                {
                    self.entries.remove(i);
                    self.selected = self.selected.and_then(|s| match s.cmp(&i) {
                        std::cmp::Ordering::Less => Some(s),
                        std::cmp::Ordering::Equal => None,
                        std::cmp::Ordering::Greater => Some(s - 1),
                    });
                }
                Some(i) => self.entries[i].state = state,
                None => self.entries.push(LibraryEntry {
                    name: style_name(&c.path),
                    path: c.path.clone(),
                    shipped: !c.user,
                    state,
                }),
            }
            if c.user {
                done.push((c.path, c.result));
            }
        }
        done
    }

    /// Entries that can be used as references.
    pub fn usable(&self) -> impl Iterator<Item = &LibraryEntry> {
        self.entries
            .iter()
            .filter(|e| matches!(e.state, EntryState::Ready { .. }))
    }

    pub fn is_checking(&self) -> bool {
        self.entries
            .iter()
            .any(|e| matches!(e.state, EntryState::Checking))
    }

    /// The reference a new style clip gets: the selected entry, else the first usable one.
    pub fn default_reference(&self) -> Option<&LibraryEntry> {
        self.selected
            .and_then(|i| self.entries.get(i))
            .filter(|e| matches!(e.state, EntryState::Ready { .. }))
            .or_else(|| self.usable().find(|e| e.name == "normal"))
            .or_else(|| self.usable().next())
    }
}

impl Default for StyleLibrary {
    fn default() -> Self {
        Self::new()
    }
}
