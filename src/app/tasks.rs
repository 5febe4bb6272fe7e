//! Work the app does off the UI thread (project load and save, export, autosave, file dialogs) and
//! what it does with the results when they come back.

use super::commands::Dialog;
use super::file_browser::FileBrowser;
use super::*;
use crate::io::retarget::Character;

/// A desktop dialog that returns nothing sooner than this was never shown.
const NO_PORTAL_SECONDS: std::time::Duration = std::time::Duration::from_millis(700);

/// Results of background work.
pub(super) enum TaskDone {
    Loaded {
        path: PathBuf,
        result: Result<Box<Timeline>, String>,
        /// The take saved beside it, if any.
        take: Result<Option<Box<project::SavedTake>>, String>,
        /// Style clips' files that are not there.
        missing: Vec<PathBuf>,
    },
    Saved {
        path: PathBuf,
        snapshot: Box<Timeline>,
        result: Result<(), String>,
        /// Frames of the take written beside it (`None`: no current take to keep).
        take: Option<Result<usize, String>>,
    },
    Exported {
        path: PathBuf,
        /// Frames written.
        result: Result<usize, String>,
        /// The character it was put on, if any.
        character: Option<PathBuf>,
    },
    CharacterLoaded {
        path: PathBuf,
        result: Result<Arc<Character>, String>,
    },
    /// A take put on the character for the viewport.
    OnCharacter {
        take: Arc<Motion>,
        result: Result<Arc<Motion>, String>,
    },
    /// The take saved beside a restored document's project, for its locks.
    RestoredTake {
        path: PathBuf,
        take: Result<Option<Box<project::SavedTake>>, String>,
    },
}

impl Studio {
    pub(super) fn task_done(&mut self, t: TaskDone, now: f64) {
        match t {
            TaskDone::Loaded {
                path,
                result,
                take,
                missing,
            } => match result {
                Ok(tl) => {
                    self.missing_references = missing.iter().cloned().collect();
                    self.replace_document(*tl, Some(path.clone()), now);
                    self.push_recent(&path);
                    let what = format!("Opened {}", path.display());
                    self.adopt_saved_take(&path, take, what, now);
                    if !missing.is_empty() {
                        let names: Vec<String> =
                            missing.iter().map(|p| p.display().to_string()).collect();
                        self.status.error(format!(
                            "{} style clip file(s) missing: {}. The clips are kept (marked on the \
                             timeline) and generate as if absent until their files are back or \
                             they get another reference.",
                            missing.len(),
                            names.join(", ")
                        ));
                    }
                }
                Err(e) => self.status.error(e),
            },
            TaskDone::Saved {
                path,
                snapshot,
                result,
                take,
            } => match result {
                Ok(()) => {
                    if let Some(Err(e)) = take {
                        self.status
                            .error(format!("Saved the project, but not its take: {e}"));
                    }
                    if *self.editor.timeline() == *snapshot {
                        self.editor.mark_saved();
                        self.force_dirty = false;
                    }
                    self.path = Some(path.clone());
                    self.push_recent(&path);
                    self.status.info(format!("Saved {}", path.display()));
                    if let Some(g) = self.after_save.take() {
                        self.run_guarded(g);
                    }
                }
                Err(e) => {
                    self.after_save = None;
                    self.status.error(e);
                }
            },
            TaskDone::RestoredTake { path, take } => {
                let what = format!("Restored the work on {}", path.display());
                self.adopt_saved_take(&path, take, what, now)
            }
            TaskDone::Exported {
                path,
                result,
                character,
            } => match result {
                Ok(frames) => self.status.info(format!(
                    "Exported {} ({frames} frames, {})",
                    path.display(),
                    match character {
                        Some(c) => format!("on the character {}", c.display()),
                        None => "on the model skeleton".to_string(),
                    }
                )),
                Err(e) => self.status.error(e),
            },
            TaskDone::CharacterLoaded { path, result } => match result {
                Ok(c) => {
                    self.status.info(format!(
                        "Exports now put the motion on {} ({} joints); File > Export on the \
                         model skeleton goes back.",
                        path.display(),
                        c.skeleton.len()
                    ));
                    self.character = Some(c);
                    self.character_view.reset();
                }
                Err(e) => self.status.error(e),
            },
            TaskDone::OnCharacter { take, result } => self.character_take_done(take, result),
        }
    }

    /// Save (or Save As: relocate references to the new folder first) on a thread. The finished
    /// take of exactly this document is written beside it (`project::take_path`).
    pub(super) fn save_to(&mut self, path: PathBuf, save_as: bool) {
        let path = std::path::absolute(&path).unwrap_or(path);
        if save_as {
            self.editor.relocate(Some(project::project_dir_of(&path)));
        }
        let snapshot = Box::new(self.editor.timeline().clone());
        let dir = project::project_dir_of(&path);
        let take = self.generation.current_take(&self.compiled).map(|m| {
            let latent = self.generation.latent_of(&m);
            (m, project::fingerprint(&self.compiled, Some(&dir)), latent)
        });
        self.spawn_task(move || {
            let result = project::save(&path, &snapshot).map_err(|e| e.to_string());
            let take = match (&result, take) {
                (Ok(()), Some((m, conditions, latent))) => Some(
                    project::save_take(
                        &project::take_path(&path),
                        &m,
                        &conditions,
                        latent.as_ref(),
                    )
                    .map(|()| m.num_frames())
                    .map_err(|e| e.to_string()),
                ),
                _ => None,
            };
            TaskDone::Saved {
                path,
                snapshot,
                result,
                take,
            }
        });
    }

    /// The take saved beside `path`, for a document just opened or restored: the current take when
    /// it was generated from the document as it is (nothing regenerates); else, when the document locks frames and the take has its length, the take those frames
    /// are kept from (a lock means "keep these frames", also after a restore or another seed);
    /// otherwise it is said why it is not used.
    fn adopt_saved_take(
        &mut self,
        path: &Path,
        take: Result<Option<Box<project::SavedTake>>, String>,
        opened: String,
        now: f64,
    ) {
        match take {
            Ok(Some(t)) => {
                let dir = project::project_dir_of(path);
                let conditions = project::fingerprint(&self.compiled, Some(&dir));
                let fits = t.motion.num_frames() == self.compiled.frames as usize;
                let frames = t.motion.num_frames();
                if t.conditions == conditions && fits {
                    let t = *t;
                    self.generation
                        .adopt(&self.compiled, Arc::new(t.motion), t.latent);
                    self.status
                        .info(format!("{opened} with its saved take ({frames} frames)."));
                } else if fits && !self.generation.locks.is_empty() {
                    let t = *t;
                    self.generation
                        .adopt_for_locks(Arc::new(t.motion), t.latent, now);
                    self.status.info(format!(
                        "{opened}: its locked frames are kept from the saved take, the rest is \
                         generated again."
                    ));
                } else {
                    self.status.info(format!(
                        "{opened}. Its saved take is of an earlier version of the project, so it \
                         is generated again."
                    ));
                }
            }
            Ok(None) => self.status.info(opened),
            Err(e) => self
                .status
                .error(format!("{opened}, but not its saved take: {e}")),
        }
    }

    /// Runs `work` off the UI thread: its result comes back as a [`TaskDone`] on the next frame, and
    /// the UI wakes for it. `busy` counts it until then.
    pub(super) fn spawn_task(&mut self, work: impl FnOnce() -> TaskDone + Send + 'static) {
        let tx = self.task_tx.clone();
        let wake = self.wake();
        self.busy += 1;
        std::thread::spawn(move || {
            let _ = tx.send(work());
            wake();
        });
    }

    pub(super) fn export(&mut self, format: MotionFormat, path: PathBuf) {
        let Some(motion) = self.generation.result.clone() else {
            if self.generation.is_running() {
                self.status.info(format!(
                    "Exporting to {} when the generation in progress finishes.",
                    path.display()
                ));
                self.pending_export = Some((format, path));
            } else {
                self.status.error(
                    "Nothing to export yet: generate the motion first (Generate in the right panel).",
                );
            }
            return;
        };
        let region = self
            .timeline()
            .loop_region()
            .filter(|_| self.export_loop_only);
        let character = self.character.clone();
        self.spawn_task(move || {
            let motion = match region {
                Some((s, e)) => Arc::new(motion.slice(s as usize, e as usize)),
                None => motion,
            };
            let result = match &character {
                Some(c) => crate::io::export_on_character(&path, format, &motion, c)
                    .map(|m| m.num_frames()),
                None => {
                    crate::io::export_motion(&path, format, &motion).map(|()| motion.num_frames())
                }
            }
            .map_err(|e| e.to_string());
            TaskDone::Exported {
                path,
                result,
                character: character.map(|c| c.path.clone()),
            }
        });
    }

    /// Read a character off the UI thread; exports use it once it has passed the mapping.
    pub(super) fn load_character(&mut self, path: PathBuf) {
        self.status
            .info(format!("Reading the character {} …", path.display()));
        self.spawn_task(move || TaskDone::CharacterLoaded {
            result: Character::load(&path)
                .map(Arc::new)
                .map_err(|e| e.to_string()),
            path,
        });
    }

    /// Start the library check of a user's style clip; returns the path its result will name.
    pub(super) fn import_style(&mut self, p: PathBuf) -> PathBuf {
        self.status.info(format!("Checking {} …", p.display()));
        let wake = self.wake();
        self.library.import(p, wake)
    }

    /// Where a file chooser for `kind` starts: imports in the folder a file was last chosen in,
    /// else the shipped styles; the rest in the project's folder, else the last folder, else the
    /// working folder.
    pub(super) fn dialog_start(&self, kind: Dialog) -> PathBuf {
        let project = self
            .path
            .as_ref()
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .or_else(|| self.timeline().project_dir().map(Path::to_path_buf));
        let recent = self.recent_folders.first().cloned();
        let (first, fallback) = match kind {
            Dialog::ImportStyle | Dialog::Character => (recent, self.assets_dir.join("styles")),
            _ => (
                project.or(recent),
                std::env::current_dir().unwrap_or_else(|_| PathBuf::from("/")),
            ),
        };
        first.filter(|d| d.is_dir()).unwrap_or(fallback)
    }

    /// A file chooser for `kind`; the chosen path comes back as `kind`'s command. The desktop's
    /// dialog runs on a thread; when it comes back empty at once (no portal), or after that once,
    /// the app's own browser opens instead.
    pub(super) fn dialog(&mut self, kind: Dialog) {
        let start = self.dialog_start(kind);
        if self.builtin_files {
            self.open_browser(kind, start);
            return;
        }
        let tx = self.tx.clone();
        let wake = self.wake();
        self.status.info("Waiting for the file dialog…");
        std::thread::spawn(move || {
            let asked = std::time::Instant::now();
            let d = rfd::FileDialog::new().set_directory(&start);
            let chosen = match kind {
                Dialog::OpenProject => d.add_filter("FlexMoGen project", &["json"]).pick_file(),
                Dialog::SaveProject => d
                    .add_filter("FlexMoGen project", &["json"])
                    .set_file_name(kind.default_name())
                    .save_file(),
                Dialog::ImportStyle => d.add_filter("BVH motion", &["bvh"]).pick_file(),
                Dialog::Character => d
                    .add_filter("BVH or glTF rig", kind.extensions())
                    .pick_file(),
                Dialog::Export(f) => d
                    .add_filter(f.extension(), &[f.extension()])
                    .set_file_name(kind.default_name())
                    .save_file(),
            };
            let c = match chosen {
                Some(p) => kind.command(p),
                // No person closes a dialog this fast: there was none.
                None if asked.elapsed() < NO_PORTAL_SECONDS => AppCommand::NoPortal(kind),
                None => AppCommand::DialogClosed,
            };
            let _ = tx.send(c);
            wake();
        });
    }

    pub(super) fn open_browser(&mut self, kind: Dialog, start: PathBuf) {
        let notify = self.notify();
        self.modal = Some(ModalState::Files(Box::new(FileBrowser::new(
            kind, start, &notify,
        ))));
    }

    /// The app's browser chose `path`: its folder joins the recent folders, and `kind`'s command
    /// runs.
    pub(super) fn browser_chose(&mut self, kind: Dialog, path: PathBuf) {
        if let Some(dir) = path.parent() {
            push_front_unique(&mut self.recent_folders, dir);
        }
        let _ = self.tx.send(kind.command(path));
    }

    /// The recovered or journaled work is no longer needed (saved, or discarded by the user).
    /// The recovery journal goes, and the document as it is now counts as answered for: the frames
    /// until the window closes (after File > Quit, Discard) do not write it again. A later edit does.
    pub(super) fn discard_recovery(&mut self) {
        if let Some(j) = &self.journal {
            j.discard();
        }
        self.journaled = None;
        self.discarded = Some(self.editor.timeline().clone());
    }

    /// Once per frame: a committed change (not a drag in progress) of unsaved work is appended to
    /// the recovery journal at once, so a crash loses no edit; back at the saved state, the journal
    /// goes.
    pub(super) fn journal_changes(&mut self) {
        let Some(j) = &self.journal else {
            return;
        };
        if let Some(e) = j.take_error() {
            self.status
                .error(format!("Recovery journal not written: {e}"));
        }
        if self.editor.in_gesture() || matches!(self.modal, Some(ModalState::Recovery(_))) {
            return;
        }
        if !self.is_dirty() {
            if self.journaled.is_some() {
                self.discard_recovery();
            }
            return;
        }
        if self.journaled.as_ref() == Some(self.editor.timeline())
            || self.discarded.as_ref() == Some(self.editor.timeline())
        {
            return;
        }
        j.append(self.editor.timeline(), self.path.as_deref());
        self.journaled = Some(self.editor.timeline().clone());
    }
}
