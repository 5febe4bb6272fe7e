//! Work the app does off the UI thread (project load and save, export, autosave, file dialogs) and
//! what it does with the results when they come back.

use super::*;

/// Results of background work.
pub(super) enum TaskDone {
    Loaded {
        path: PathBuf,
        result: Result<Box<Timeline>, String>,
    },
    Saved {
        path: PathBuf,
        snapshot: Box<Timeline>,
        result: Result<(), String>,
    },
    Exported {
        path: PathBuf,
        /// Frames written.
        result: Result<usize, String>,
    },
    Autosaved(Result<PathBuf, String>),
}

#[derive(Clone, Copy, Debug)]
pub(super) enum Dialog {
    OpenProject,
    SaveProject,
    ImportStyle,
    Export(MotionFormat),
}

impl Studio {
    pub(super) fn task_done(&mut self, t: TaskDone, now: f64) {
        match t {
            TaskDone::Loaded { path, result } => match result {
                Ok(tl) => {
                    self.replace_document(*tl, Some(path.clone()), now);
                    self.push_recent(&path);
                    self.status.info(format!("Opened {}", path.display()));
                }
                Err(e) => self.status.error(e),
            },
            TaskDone::Saved {
                path,
                snapshot,
                result,
            } => match result {
                Ok(()) => {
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
            TaskDone::Exported { path, result } => match result {
                Ok(frames) => self
                    .status
                    .info(format!("Exported {} ({frames} frames)", path.display())),
                Err(e) => self.status.error(e),
            },
            TaskDone::Autosaved(r) => {
                if let Err(e) = r {
                    self.status.error(format!("Autosave failed: {e}"));
                }
            }
        }
    }

    /// Save (or Save As: relocate references to the new folder first) on a thread.
    pub(super) fn save_to(&mut self, path: PathBuf, save_as: bool) {
        let path = std::path::absolute(&path).unwrap_or(path);
        if save_as {
            self.editor.relocate(Some(project::project_dir_of(&path)));
        }
        let snapshot = Box::new(self.editor.timeline().clone());
        let recovery = self.recovery_path.clone();
        self.spawn_task(move || {
            let result = project::save(&path, &snapshot).map_err(|e| e.to_string());
            if result.is_ok() {
                if let Some(r) = recovery {
                    let _ = project::discard_recovery_at(&r);
                }
            }
            TaskDone::Saved {
                path,
                snapshot,
                result,
            }
        });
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
        self.spawn_task(move || {
            let motion = match region {
                Some((s, e)) => Arc::new(motion.slice(s as usize, e as usize)),
                None => motion,
            };
            let result = crate::io::export_motion(&path, format, &motion)
                .map(|()| motion.num_frames())
                .map_err(|e| e.to_string());
            TaskDone::Exported { path, result }
        });
    }

    /// Start the library check of a user's style clip; returns the path its result will name.
    pub(super) fn import_style(&mut self, p: PathBuf) -> PathBuf {
        self.status.info(format!("Checking {} …", p.display()));
        let wake = self.wake();
        self.library.import(p, wake)
    }

    /// A file dialog on a thread; the chosen path comes back as a command.
    pub(super) fn dialog(
        &mut self,
        kind: Dialog,
        then: impl FnOnce(PathBuf) -> AppCommand + Send + 'static,
    ) {
        let tx = self.tx.clone();
        let wake = self.wake();
        let start_dir = self
            .path
            .as_ref()
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .or_else(|| self.timeline().project_dir().map(Path::to_path_buf));
        let styles = self.assets_dir.join("styles");
        self.status.info("Waiting for the file dialog…");
        std::thread::spawn(move || {
            let d = rfd::FileDialog::new();
            let d = match &start_dir {
                Some(dir) => d.set_directory(dir),
                None => d,
            };
            let chosen = match kind {
                Dialog::OpenProject => d.add_filter("FlexMoGen project", &["json"]).pick_file(),
                Dialog::SaveProject => d
                    .add_filter("FlexMoGen project", &["json"])
                    .set_file_name("project.json")
                    .save_file(),
                Dialog::ImportStyle => d
                    .set_directory(&styles)
                    .add_filter("BVH motion", &["bvh"])
                    .pick_file(),
                Dialog::Export(f) => d
                    .add_filter(f.extension(), &[f.extension()])
                    .set_file_name(format!("motion.{}", f.extension()))
                    .save_file(),
            };
            match chosen {
                Some(p) => {
                    let _ = tx.send(then(p));
                }
                None => {
                    let _ = tx.send(AppCommand::DialogClosed);
                }
            }
            wake();
        });
    }

    pub(super) fn discard_recovery(&mut self) {
        if let Some(r) = self.recovery_path.clone() {
            // Small and best effort; a failure only means the offer comes back next start.
            std::thread::spawn(move || {
                let _ = project::discard_recovery_at(&r);
            });
        }
    }

    pub(super) fn autosave(&mut self, now: f64) {
        let Some(path) = self.recovery_path.clone() else {
            return;
        };
        if now - self.last_autosave < self.autosave_seconds || !self.is_dirty() {
            return;
        }
        self.last_autosave = now;
        if self.autosaved.as_ref() == Some(self.editor.timeline()) {
            return;
        }
        let snapshot = self.editor.timeline().clone();
        self.autosaved = Some(snapshot.clone());
        let project = self.path.clone();
        self.spawn_task(move || {
            let r = project::save_recovery_to(&path, &snapshot, project.as_deref())
                .map(|()| path)
                .map_err(|e| e.to_string());
            TaskDone::Autosaved(r)
        });
    }
}
