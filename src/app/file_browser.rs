//! The app's own file browser, used whenever the desktop's file chooser is not there (rfd then
//! returns nothing at once: no D-Bus portal), so Save, Open, Import and Export always reach a file.
//! This is its state and rules; `panels::files` draws it. Folders are listed off the UI thread.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver};

use super::commands::Dialog;
use super::generation::Notify;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    pub name: String,
    pub is_dir: bool,
    /// Bytes (0 for folders).
    pub size: u64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Listing {
    Loading,
    Ready(Vec<Entry>),
    Failed(String),
}

/// Reads a folder: subfolders first, then files, each by name ignoring case; hidden entries left out.
pub fn read_folder(dir: &Path) -> Result<Vec<Entry>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut out = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        // Follows links, so a linked folder opens like a folder.
        let Ok(meta) = std::fs::metadata(e.path()) else {
            continue;
        };
        out.push(Entry {
            name,
            is_dir: meta.is_dir(),
            size: if meta.is_dir() { 0 } else { meta.len() },
        });
    }
    out.sort_by(|a, b| {
        b.is_dir
            .cmp(&a.is_dir)
            .then_with(|| a.name.to_lowercase().cmp(&b.name.to_lowercase()))
    });
    Ok(out)
}

/// A size as a person reads it.
pub fn human_size(bytes: u64) -> String {
    match bytes {
        b if b < 1024 => format!("{b} B"),
        b if b < 1024 * 1024 => format!("{:.1} KB", b as f64 / 1024.0),
        b if b < 1024 * 1024 * 1024 => format!("{:.1} MB", b as f64 / (1024.0 * 1024.0)),
        b => format!("{:.1} GB", b as f64 / (1024.0 * 1024.0 * 1024.0)),
    }
}

/// A folder and what reading it gave.
type FolderRead = (PathBuf, Result<Vec<Entry>, String>);

/// The browser on screen: a folder, its listing, the name being typed.
#[derive(Debug)]
pub struct FileBrowser {
    pub purpose: Dialog,
    pub dir: PathBuf,
    /// The folder field, as typed.
    pub dir_text: String,
    /// The file name field, as typed (a name in `dir`, or a whole path).
    pub name: String,
    pub show_all: bool,
    pub listing: Listing,
    /// Index into `visible()` of the highlighted entry.
    pub selected: Option<usize>,
    /// A Save onto this existing file waits for a second confirm.
    pub replace_armed: Option<PathBuf>,
    /// Why the last confirm did not choose a file.
    pub message: Option<String>,
    pending: Option<Receiver<FolderRead>>,
}

impl FileBrowser {
    pub fn new(purpose: Dialog, dir: PathBuf, notify: &Notify) -> Self {
        let mut b = FileBrowser {
            purpose,
            dir: PathBuf::new(),
            dir_text: String::new(),
            name: purpose.default_name(),
            show_all: false,
            listing: Listing::Loading,
            selected: None,
            replace_armed: None,
            message: None,
            pending: None,
        };
        b.go_to(dir, notify);
        b
    }

    /// Lists `dir` on a thread; the listing lands in [`FileBrowser::poll`].
    pub fn go_to(&mut self, dir: PathBuf, notify: &Notify) {
        let dir = std::path::absolute(&dir).unwrap_or(dir);
        self.dir_text = dir.display().to_string();
        self.dir = dir.clone();
        self.listing = Listing::Loading;
        self.selected = None;
        self.replace_armed = None;
        self.message = None;
        let (tx, rx) = mpsc::channel();
        self.pending = Some(rx);
        let notify = notify.clone();
        std::thread::spawn(move || {
            let r = read_folder(&dir);
            let _ = tx.send((dir, r));
            notify();
        });
    }

    pub fn up(&mut self, notify: &Notify) {
        if let Some(parent) = self.dir.parent().map(Path::to_path_buf) {
            self.go_to(parent, notify);
        }
    }

    /// Takes a finished listing (only the folder asked for last).
    pub fn poll(&mut self) {
        let Some(rx) = &self.pending else {
            return;
        };
        if let Ok((dir, r)) = rx.try_recv() {
            self.pending = None;
            if dir == self.dir {
                self.listing = match r {
                    Ok(v) => Listing::Ready(v),
                    Err(e) => Listing::Failed(e),
                };
            }
        }
    }

    pub fn is_loading(&self) -> bool {
        self.pending.is_some()
    }

    fn wanted(&self, e: &Entry) -> bool {
        e.is_dir
            || self.show_all
            || Path::new(&e.name)
                .extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| {
                    self.purpose
                        .extensions()
                        .iter()
                        .any(|w| x.eq_ignore_ascii_case(w))
                })
    }

    /// The entries shown: folders, and files of the purpose's types unless all are shown.
    pub fn visible(&self) -> Vec<&Entry> {
        match &self.listing {
            Listing::Ready(v) => v.iter().filter(|e| self.wanted(e)).collect(),
            _ => Vec::new(),
        }
    }

    /// A click: the entry is highlighted and a file's name goes into the name field.
    pub fn select(&mut self, index: usize) {
        let Some(e) = self.visible().get(index).map(|e| (*e).clone()) else {
            return;
        };
        self.selected = Some(index);
        if !e.is_dir {
            self.name = e.name;
            self.replace_armed = None;
        }
    }

    /// A double click: a folder opens, a file is chosen (a Save onto it still asks to replace).
    pub fn activate(&mut self, index: usize, notify: &Notify) -> Option<PathBuf> {
        let e = self.visible().get(index).map(|e| (*e).clone())?;
        if e.is_dir {
            self.go_to(self.dir.join(&e.name), notify);
            return None;
        }
        self.name = e.name;
        self.confirm(notify)
    }

    /// Enter in the folder field: a folder opens; a file's path (or a new one, to write) is taken as
    /// the name.
    pub fn submit_folder(&mut self, notify: &Notify) -> Option<PathBuf> {
        let typed = expand_home(self.dir_text.trim());
        if typed.is_dir() {
            self.go_to(typed, notify);
            None
        } else if (typed.is_file() || self.purpose.writes())
            && typed.parent().is_some_and(Path::is_dir)
            && typed.file_name().is_some()
        {
            self.name = typed.display().to_string();
            self.confirm(notify)
        } else {
            self.message = Some(format!("No such folder: {}", typed.display()));
            None
        }
    }

    /// The action button (or Enter in the name field): the chosen path, or `None` with a reason in
    /// `message` (or a folder opened, or a Save waiting for "Replace").
    pub fn confirm(&mut self, notify: &Notify) -> Option<PathBuf> {
        self.message = None;
        let name = self.name.trim();
        if name.is_empty() {
            self.message = Some("Type a file name, or pick a file.".into());
            return None;
        }
        let typed = expand_home(name);
        let mut path = if typed.is_absolute() {
            typed
        } else {
            self.dir.join(typed)
        };
        if path.is_dir() {
            self.name = if self.purpose.writes() {
                self.purpose.default_name()
            } else {
                String::new()
            };
            self.go_to(path, notify);
            return None;
        }
        if self.purpose.writes() {
            if path.extension().is_none() {
                path.set_extension(self.purpose.extensions()[0]);
            }
            match path.parent() {
                Some(p) if p.is_dir() => {}
                _ => {
                    self.message = Some(format!("No such folder: {}", path.display()));
                    return None;
                }
            }
            if path.exists() && self.replace_armed.as_ref() != Some(&path) {
                self.message = Some(format!(
                    "{} exists. {} again to replace it.",
                    path.file_name().unwrap_or_default().to_string_lossy(),
                    self.purpose.action()
                ));
                self.replace_armed = Some(path);
                return None;
            }
        } else if !path.is_file() {
            self.message = Some(format!("No such file: {}", path.display()));
            return None;
        }
        Some(path)
    }

    /// The confirm button reads "Replace" while a Save onto an existing file waits.
    pub fn action_label(&self) -> &'static str {
        if self.replace_armed.is_some() {
            "Replace"
        } else {
            self.purpose.action()
        }
    }
}

/// `~` and `~/…` as the home folder, as shells do.
fn expand_home(typed: &str) -> PathBuf {
    let home = std::env::var_os("HOME").map(PathBuf::from);
    match (typed, home) {
        ("~", Some(h)) => h,
        (t, Some(h)) if t.starts_with("~/") => h.join(&t[2..]),
        (t, _) => PathBuf::from(t),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn notify() -> Notify {
        Arc::new(|| {})
    }

    fn ready(b: &mut FileBrowser) {
        for _ in 0..500 {
            b.poll();
            if !b.is_loading() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        panic!("listing never came");
    }

    #[test]
    fn lists_folders_first_and_filters_by_type() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("b.json"), "{}").unwrap();
        std::fs::write(d.path().join("A.bvh"), "x").unwrap();
        std::fs::write(d.path().join(".hidden.json"), "x").unwrap();
        std::fs::create_dir(d.path().join("zz")).unwrap();
        let n = notify();
        let mut b = FileBrowser::new(Dialog::OpenProject, d.path().into(), &n);
        ready(&mut b);
        let names: Vec<_> = b.visible().iter().map(|e| e.name.clone()).collect();
        assert_eq!(names, ["zz", "b.json"]);
        b.show_all = true;
        let names: Vec<_> = b.visible().iter().map(|e| e.name.clone()).collect();
        assert_eq!(names, ["zz", "A.bvh", "b.json"]);
    }

    #[test]
    fn save_adds_the_extension_and_asks_before_replacing() {
        let d = tempfile::tempdir().unwrap();
        let n = notify();
        let mut b = FileBrowser::new(Dialog::SaveProject, d.path().into(), &n);
        ready(&mut b);
        b.name = "shot".into();
        let p = b.confirm(&n).unwrap();
        assert_eq!(p, d.path().join("shot.json"));
        std::fs::write(&p, "{}").unwrap();
        assert_eq!(b.confirm(&n), None);
        assert!(b.message.as_deref().unwrap().contains("replace"));
        assert_eq!(b.action_label(), "Replace");
        assert_eq!(b.confirm(&n), Some(p));
    }

    #[test]
    fn open_refuses_missing_files_and_enters_folders() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir(d.path().join("sub")).unwrap();
        let n = notify();
        let mut b = FileBrowser::new(Dialog::ImportStyle, d.path().into(), &n);
        ready(&mut b);
        b.name = "nope.bvh".into();
        assert_eq!(b.confirm(&n), None);
        assert!(b.message.as_deref().unwrap().contains("No such file"));
        assert_eq!(b.activate(0, &n), None);
        assert_eq!(b.dir, d.path().join("sub"));
        b.up(&n);
        assert_eq!(b.dir, d.path());
        b.dir_text = d.path().join("missing").display().to_string();
        assert_eq!(b.submit_folder(&n), None);
        assert!(b.message.as_deref().unwrap().contains("No such folder"));
    }
}
