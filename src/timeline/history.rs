//! Undo/redo by snapshots (like egui's `Undoer`): the document is small, so whole copies are simpler and
//! more robust than inverse edits. A gesture (a drag) coalesces into one undo step.

use std::collections::VecDeque;
use std::path::PathBuf;

use super::document::Timeline;
use super::edit::{Applied, Edit, EditError};

/// Default number of undo steps kept.
pub const DEFAULT_HISTORY: usize = 200;

/// The document together with its history. Owning both means every change goes through the history.
#[derive(Clone, Debug)]
pub struct Editor {
    doc: Timeline,
    /// States before each committed change, oldest first, with their revision numbers.
    undo: VecDeque<(Timeline, u64)>,
    redo: Vec<(Timeline, u64)>,
    limit: usize,
    /// The state at the start of the open gesture.
    gesture: Option<Timeline>,
    revision: u64,
    next_revision: u64,
    saved_revision: Option<u64>,
}

impl Editor {
    pub fn new(doc: Timeline) -> Self {
        Editor {
            doc,
            undo: VecDeque::new(),
            redo: Vec::new(),
            limit: DEFAULT_HISTORY,
            gesture: None,
            revision: 0,
            next_revision: 1,
            saved_revision: Some(0),
        }
    }

    pub fn timeline(&self) -> &Timeline {
        &self.doc
    }

    pub fn into_timeline(self) -> Timeline {
        self.doc
    }

    /// Apply an edit as one undo step, or as part of the open gesture.
    pub fn apply(&mut self, edit: Edit) -> Result<Applied, EditError> {
        let before = self.gesture.is_none().then(|| self.doc.clone());
        let applied = self.doc.apply(edit)?;
        if let (Some(before), true) = (before, applied.changed) {
            self.commit(before);
        }
        Ok(applied)
    }

    /// Start a continuous change (a drag): edits until [`Self::end_gesture`] make one undo step.
    /// Calling it again while a gesture is open does nothing, so a widget may call it every frame.
    pub fn begin_gesture(&mut self) {
        if self.gesture.is_none() {
            self.gesture = Some(self.doc.clone());
        }
    }

    pub fn in_gesture(&self) -> bool {
        self.gesture.is_some()
    }

    /// Replace the gesture's effect so far by `edit` applied to the state at gesture start: a drag sends
    /// its *total* delta every frame, so clamping against a neighbour never drifts. Opens a gesture if
    /// none is open. On error the document keeps the previous preview.
    pub fn update_gesture(&mut self, edit: Edit) -> Result<Applied, EditError> {
        self.begin_gesture();
        let start = self.gesture.as_ref().expect("open");
        let mut next = start.clone();
        let mut applied = next.apply(edit)?;
        applied.changed = next != self.doc;
        self.doc = next;
        Ok(applied)
    }

    /// Close the gesture; returns whether it changed the document (and so made an undo step).
    pub fn end_gesture(&mut self) -> bool {
        let Some(start) = self.gesture.take() else {
            return false;
        };
        if start == self.doc {
            return false;
        }
        self.commit(start);
        true
    }

    /// Abandon the gesture and restore the state it started from (Escape during a drag).
    pub fn cancel_gesture(&mut self) {
        if let Some(start) = self.gesture.take() {
            self.restore(start);
        }
    }

    /// Undo one step (closing an open gesture first). Returns false when there is nothing to undo.
    pub fn undo(&mut self) -> bool {
        self.end_gesture();
        let Some((prev, rev)) = self.undo.pop_back() else {
            return false;
        };
        let cur = std::mem::replace(&mut self.doc, prev.clone());
        self.keep_bookkeeping(&cur);
        self.redo.push((cur, self.revision));
        self.revision = rev;
        true
    }

    pub fn redo(&mut self) -> bool {
        self.end_gesture();
        let Some((next, rev)) = self.redo.pop() else {
            return false;
        };
        let cur = std::mem::replace(&mut self.doc, next);
        self.keep_bookkeeping(&cur);
        self.undo.push_back((cur, self.revision));
        self.revision = rev;
        true
    }

    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty() || self.gesture.as_ref().is_some_and(|s| *s != self.doc)
    }

    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    /// Number of undo steps kept; older ones are dropped first.
    pub fn set_history_limit(&mut self, limit: usize) {
        self.limit = limit.max(1);
        while self.undo.len() > self.limit {
            self.undo.pop_front();
        }
    }

    pub fn clear_history(&mut self) {
        self.undo.clear();
        self.redo.clear();
    }

    /// Whether the document differs from the last saved (or loaded) state, across undo and redo.
    pub fn is_dirty(&self) -> bool {
        let previewing = self.gesture.as_ref().is_some_and(|s| *s != self.doc);
        previewing || self.saved_revision != Some(self.revision)
    }

    /// Call after a successful save.
    pub fn mark_saved(&mut self) {
        self.end_gesture();
        self.saved_revision = Some(self.revision);
    }

    /// After "Save As" into another directory: relocate the document and every history state (see
    /// [`Timeline::relocate`]), so undo does not bring back paths relative to the old place.
    pub fn relocate(&mut self, dir: Option<PathBuf>) {
        self.end_gesture();
        self.doc.relocate(dir.clone());
        for (t, _) in self.undo.iter_mut().chain(self.redo.iter_mut()) {
            t.relocate(dir.clone());
        }
    }

    /// Set the directory relative references are read against, here and in history (no rewriting).
    pub fn set_project_dir(&mut self, dir: Option<PathBuf>) {
        self.end_gesture();
        self.doc.set_project_dir(dir.clone());
        for (t, _) in self.undo.iter_mut().chain(self.redo.iter_mut()) {
            t.set_project_dir(dir.clone());
        }
    }

    fn commit(&mut self, before: Timeline) {
        self.undo.push_back((before, self.revision));
        while self.undo.len() > self.limit {
            self.undo.pop_front();
        }
        self.redo.clear();
        self.revision = self.next_revision;
        self.next_revision += 1;
    }

    fn restore(&mut self, state: Timeline) {
        let cur = std::mem::replace(&mut self.doc, state);
        self.keep_bookkeeping(&cur);
    }

    /// Ids stay unique forever and the project location is not history.
    fn keep_bookkeeping(&mut self, replaced: &Timeline) {
        self.doc.next_id = self.doc.next_id.max(replaced.next_id);
        self.doc.project_dir = replaced.project_dir.clone();
    }
}
