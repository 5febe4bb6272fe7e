//! The open document's life in the app: compiling it for generation, replacing it on open, New and
//! restore, what follows every edit (recompile, journal, auto-regenerate), and the close guard.

use super::*;

impl Studio {
    /// What generation gets from the document: its conditions without the missing files.
    pub(super) fn compile_document(&self) -> CompiledTimeline {
        self.editor
            .timeline()
            .compile()
            .without_references(&self.missing_references)
    }

    pub(super) fn replace_document(&mut self, tl: Timeline, path: Option<PathBuf>, now: f64) {
        self.editor = Editor::new(tl);
        self.path = path;
        self.force_dirty = false;
        self.timeline_ui.editing = None;
        self.inspector_prompt = None;
        self.view.selection.clear();
        self.view.sync(self.editor.timeline());
        let w = self
            .ctx
            .as_ref()
            .map_or(1280.0, |c| c.content_rect().width());
        TimelineWidget::fit(&mut self.view, self.editor.timeline(), w);
        // The new document's character is framed as soon as it has one.
        self.viewport.frame_character += 1;
        self.document_changed(now);
    }

    /// Recompile; a change of conditions restarts generation (debounced, when auto is on).
    pub(super) fn document_changed(&mut self, now: f64) {
        self.generation.locks = self
            .editor
            .timeline()
            .locks()
            .iter()
            .map(|&(a, b)| a..b)
            .collect();
        let compiled = self.compile_document();
        if compiled != self.compiled {
            self.compiled = compiled;
            if !self.generation.recall(&self.compiled) {
                self.generation.on_edit(now);
                if self.compiled.is_blank() {
                    // An empty timeline has nothing to follow: File > New does not generate.
                    self.generation.hold();
                }
            }
        }
        self.view.sync(self.editor.timeline());
    }

    /// Closing the window with unsaved changes asks first.
    pub(super) fn close_guard(&mut self, ctx: &egui::Context) {
        if ctx.input(|i| i.viewport().close_requested()) && !self.allow_close {
            if self.is_dirty() {
                ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
                self.modal = Some(ModalState::Unsaved(Guarded::Quit));
            } else {
                self.discard_recovery();
            }
        }
    }
}
