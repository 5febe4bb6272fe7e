//! What the app does between frames: polling generation, the library, the prompt check and finished
//! tasks, and keeping its persisted state (recent files, imports, settings) up to date.

use super::*;

impl Studio {
    pub(super) fn poll_background(&mut self, now: f64) {
        self.persist_state();
        // The prompt check loads its own text encoder and embeds every training caption (about a
        // second of both cores): it starts once no generation is running or due, so it does not
        // slow the first take.
        if self.vocabulary_paths.is_some()
            && !self.generation.is_running()
            && self.generation.pending_in(now).is_none()
        {
            let (model, text) = self.vocabulary_paths.take().expect("checked");
            self.prompts = prompt_check::PromptCheck::start(model, text, self.notify());
        }
        self.prompts.poll();
        let notify = self.notify();
        self.generation.poll(&self.compiled, now, notify);
        if self.pending_export.is_some() && !self.generation.is_running() {
            let (format, path) = self.pending_export.take().expect("checked");
            if self.generation.result.is_some() {
                self.export(format, path);
            } else {
                self.status.error(format!(
                    "Not exported to {}: the generation ended without a take.",
                    path.display()
                ));
            }
        }
        let status = self.generation.backend_status();
        if status.is_some() && status != self.backend_status {
            if let Some(line) = &status {
                if line.starts_with(crate::inference::RANDOM_WEIGHTS) || line.starts_with("cannot")
                {
                    self.status.error(line.clone());
                } else {
                    self.status.info(line.clone());
                }
            }
            self.backend_status = status;
        }
        for (path, result) in self.library.poll() {
            let placements: Vec<_> = self
                .pending_drops
                .iter()
                .filter(|(p, _, _)| *p == path)
                .map(|&(_, lane, start)| (lane, start))
                .collect();
            self.pending_drops.retain(|(p, _, _)| *p != path);
            let name = path.display();
            match result {
                Ok(frames) => {
                    self.status.info(format!(
                        "Imported {name} ({frames} frames, {:.1} s on the model skeleton)",
                        frames as f32 / crate::motion::FPS as f32
                    ));
                    for (lane, start) in placements {
                        let _ = self.tx.send(AppCommand::Edit(Edit::AddStyleClip {
                            lane,
                            start,
                            end: start + timeline_widget::NEW_STYLE_FRAMES,
                            reference: path.clone(),
                            strength: 1.0,
                        }));
                    }
                }
                Err(e) => self
                    .status
                    .error(format!("Cannot use {name} as a style reference: {e}")),
            }
        }
        while let Ok(t) = self.task_rx.try_recv() {
            self.busy = self.busy.saturating_sub(1);
            self.task_done(t, now);
        }
        self.update_character_view();
    }

    /// Applies a persisted state at start: imported styles are checked again like new imports.
    pub(super) fn restore_state(&mut self, state: persist::AppState) {
        self.recent = state.recent.clone();
        self.recent.truncate(MAX_RECENT);
        self.recent_folders = state.recent_folders.clone();
        self.recent_folders.truncate(MAX_RECENT);
        for p in &state.imported_styles {
            let wake = self.wake();
            self.library.import(p.clone(), wake);
        }
        if let Some(g) = state.ghosts {
            self.view3d.options.ghosts.enabled = g;
        }
        if let Some(f) = state.follow {
            self.view3d.follow = f;
        }
        if let Some(u) = state.time_unit {
            self.timeline_ui.unit = u;
        }
        if let Some(t) = state.show_trajectory {
            self.view3d.options.show_trajectory = t;
        }
        if let Some(a) = state.auto_generate {
            self.generation.auto = a;
        }
        if let Some(s) = state.snap {
            self.view.snap.enabled = s;
        }
        if let Some(s) = state.snap_seconds {
            self.view.snap.grid = if s { self.editor.timeline().fps() } else { 0 };
        }
        self.saved_state = self.current_state();
    }

    pub(super) fn current_state(&self) -> persist::AppState {
        persist::AppState {
            recent: self.recent.clone(),
            recent_folders: self.recent_folders.clone(),
            imported_styles: self
                .library
                .entries
                .iter()
                .filter(|e| !e.shipped && !matches!(e.state, library::EntryState::Invalid(_)))
                .map(|e| e.path.clone())
                .collect(),
            ghosts: Some(self.view3d.options.ghosts.enabled),
            follow: Some(self.view3d.follow),
            time_unit: Some(self.timeline_ui.unit),
            show_trajectory: Some(self.view3d.options.show_trajectory),
            auto_generate: Some(self.generation.auto),
            snap: Some(self.view.snap.enabled),
            snap_seconds: Some(self.view.snap.grid > 0),
        }
    }

    /// Once per frame: write the persisted state off the UI thread when it changed.
    pub(super) fn persist_state(&mut self) {
        let Some(path) = self.state_path.clone() else {
            return;
        };
        let now = self.current_state();
        if now == self.saved_state {
            return;
        }
        self.saved_state = now.clone();
        self.state_writes.save_later(path, now);
    }

    pub(super) fn push_recent(&mut self, path: &Path) {
        push_front_unique(&mut self.recent, path);
    }
}
