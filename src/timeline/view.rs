//! View state of the timeline: everything the user changes that is not the document, kept apart so
//! undo never moves the playhead or the selection and saving never writes the zoom.

use std::collections::BTreeSet;

use super::document::{ClipId, Timeline};
use super::edit::Applied;
use super::snap::SnapSettings;

#[derive(Clone, Debug, PartialEq)]
pub struct TimelineView {
    pub playhead: u32,
    pub selection: BTreeSet<ClipId>,
    /// Horizontal zoom and scroll, owned here so the widget stays stateless.
    pub pixels_per_frame: f32,
    pub scroll_frame: f32,
    pub snap: SnapSettings,
    pub playing: bool,
}

impl Default for TimelineView {
    fn default() -> Self {
        TimelineView {
            playhead: 0,
            selection: BTreeSet::new(),
            pixels_per_frame: 3.0,
            scroll_frame: 0.0,
            snap: SnapSettings::default(),
            playing: false,
        }
    }
}

impl TimelineView {
    pub fn selected(&self) -> Vec<ClipId> {
        self.selection.iter().copied().collect()
    }

    /// Keep the view consistent with the document after an edit, undo or load: drop selected ids that
    /// no longer exist and keep the playhead inside the timeline.
    pub fn sync(&mut self, doc: &Timeline) {
        let ids: BTreeSet<ClipId> = doc.clip_ids().into_iter().collect();
        self.selection.retain(|id| ids.contains(id));
        self.playhead = self.playhead.min(doc.frames().saturating_sub(1));
    }

    /// Select what an edit created (a split, a duplicate, an added clip), as editors usually do.
    pub fn select_created(&mut self, applied: &Applied) {
        if !applied.created.is_empty() {
            self.selection = applied.created.iter().copied().collect();
        }
        for id in &applied.removed {
            self.selection.remove(id);
        }
    }

    /// Advance the playhead by `frames`, wrapping inside the loop region if there is one, else the
    /// whole timeline.
    pub fn advance(&mut self, doc: &Timeline, frames: u32) {
        let (s, e) = doc.loop_region().unwrap_or((0, doc.frames()));
        let p = if self.playhead < s || self.playhead >= e {
            s
        } else {
            self.playhead
        };
        self.playhead = s + (p - s + frames) % (e - s);
    }
}
