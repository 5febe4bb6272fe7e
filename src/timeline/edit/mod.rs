//! Edit commands and how they change the document.
//!
//! **Overlap rule (Blender NLA-like clamping):** clips on one lane never overlap, and an edit never
//! pushes or trims a neighbour. A moved clip group stops at the first neighbour (or timeline edge) any of
//! its clips would touch; a resized edge stops at the neighbour's edge and at [`MIN_CLIP_FRAMES`]; an
//! added clip is clipped to the free gap its start lies in; duplicates go to the first place after the
//! originals where they all fit. Edits that cannot be done without an overlap (moving to a lane without
//! room, adding inside a clip) fail with an [`EditError`] and change nothing: every edit is atomic.

mod clipboard;
mod markers;
mod ops;

pub use clipboard::CopiedClip;
pub use markers::MAX_MARKER_NAME;

use std::collections::HashSet;
use std::path::PathBuf;

use super::document::{each_lane_mut, ClipId, LaneId, Span, StyleClip, TextClip};
use super::document::{TextTrack, Timeline};
use super::{MAX_FRAMES, MAX_STRENGTH, MIN_CLIP_FRAMES};
use crate::inference::SamplerSettings;

/// One user-level change to the document. Positions are `i64` so a widget can pass a pointer position
/// left of 0 or past the end; they are clamped, never rejected for that.
#[derive(Clone, Debug, PartialEq)]
pub enum Edit {
    AddTextClip {
        track: usize,
        start: i64,
        end: i64,
        prompt: String,
    },
    /// `lane` is [`LaneId::Style`] or a [`LaneId::Part`].
    AddStyleClip {
        lane: LaneId,
        start: i64,
        end: i64,
        reference: PathBuf,
        strength: f32,
    },
    /// Shift clips (any lanes) by one common delta, clamped so none overlaps a clip not being moved.
    Move {
        ids: Vec<ClipId>,
        delta: i64,
    },
    /// Move a clip's start edge to `new`, clamped between its left neighbour and `end - MIN_CLIP_FRAMES`.
    ResizeStart {
        id: ClipId,
        new: i64,
    },
    /// Move a clip's end edge to `new`, clamped between `start + MIN_CLIP_FRAMES` and its right neighbour.
    ResizeEnd {
        id: ClipId,
        new: i64,
    },
    /// Cut clips in two at `frame`; the left part keeps the id. `ids: None` cuts every clip under
    /// `frame` (the playhead) on every lane where both parts would be at least `MIN_CLIP_FRAMES` long.
    SplitAt {
        ids: Option<Vec<ClipId>>,
        frame: u32,
    },
    /// Copy clips onto their own lanes, after the originals (see the module doc).
    Duplicate {
        ids: Vec<ClipId>,
    },
    /// Copies of clips ([`Timeline::copy_clips`]) on their own lanes, the earliest starting at `at`
    /// (the playhead), in one undo step; refused when one would overlap a clip or leave the project.
    Paste {
        clips: Vec<CopiedClip>,
        at: i64,
    },
    Delete {
        ids: Vec<ClipId>,
    },
    SetPrompt {
        id: ClipId,
        prompt: String,
    },
    SetStrength {
        ids: Vec<ClipId>,
        strength: f32,
    },
    SetReference {
        ids: Vec<ClipId>,
        reference: PathBuf,
    },
    /// Move clips to another lane of their kind at the same frames; fails if they do not fit there.
    MoveToLane {
        ids: Vec<ClipId>,
        lane: LaneId,
    },
    SetMute {
        lane: LaneId,
        muted: bool,
    },
    SetSolo {
        lane: LaneId,
        solo: bool,
    },
    AddTextTrack {
        name: String,
    },
    RemoveTextTrack {
        index: usize,
    },
    RenameTextTrack {
        index: usize,
        name: String,
    },
    /// `None` clears the loop; the region is clamped to the timeline.
    SetLoop {
        region: Option<(u32, u32)>,
    },
    /// Lock `[start, end)` of the take (merged with overlapping locks), or unlock it (`locked`
    /// false: the range is cut out of every lock).
    SetLock {
        start: u32,
        end: u32,
        locked: bool,
    },
    /// A marker named `name` at `frame` (refused where one is already).
    AddMarker {
        frame: u32,
        name: String,
    },
    RemoveMarker {
        frame: u32,
    },
    RenameMarker {
        frame: u32,
        name: String,
    },
    /// The marker at `from` to `to`, clamped to the timeline (refused onto another marker).
    MoveMarker {
        from: u32,
        to: u32,
    },
    /// The cross-fade into clip `id` from the clip before it, in frames (clamped to
    /// [`super::MAX_BLEND`]; 0 = a hard switch).
    SetBlend {
        id: ClipId,
        frames: u32,
    },
    /// Change the length; shrinking trims clips at the new end and drops those left too short.
    SetLength {
        frames: u32,
    },
    SetSampler(SamplerSettings),
}

/// What an edit did, for the caller to update view state (select created clips, forget removed ones).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Applied {
    /// False when the edit was valid but clamping left the document as it was (a drag against a wall).
    pub changed: bool,
    pub created: Vec<ClipId>,
    pub removed: Vec<ClipId>,
    /// For `Move`: the delta actually applied after clamping.
    pub delta: i64,
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EditError {
    #[error("no clip {0}")]
    UnknownClip(ClipId),
    #[error("no {0}")]
    UnknownLane(LaneId),
    #[error("clip {id} cannot go on the {lane}")]
    WrongLane { id: ClipId, lane: LaneId },
    #[error("clip {0} is not a text clip")]
    NotText(ClipId),
    #[error("clip {0} is not a style clip")]
    NotStyle(ClipId),
    #[error("no room on the {lane} for [{start}, {end})")]
    NoRoom { lane: LaneId, start: i64, end: i64 },
    #[error("clip {id} cannot be split at frame {frame}: both parts need {min} frames", min = MIN_CLIP_FRAMES)]
    CannotSplit { id: ClipId, frame: u32 },
    #[error("no clip to split at frame {0}")]
    NothingToSplit(u32),
    #[error("the last text track cannot be removed")]
    LastTextTrack,
    #[error("no marker at frame {0}")]
    NoMarker(u32),
    #[error("there is a marker at frame {0} already")]
    MarkerThere(u32),
    #[error("invalid value: {0}")]
    Invalid(String),
}

type Result<T> = std::result::Result<T, EditError>;

impl Timeline {
    /// Apply one edit atomically: on error the document is unchanged. Undo lives in [`super::Editor`].
    pub fn apply(&mut self, edit: Edit) -> Result<Applied> {
        let mut next = self.clone();
        let mut applied = next.apply_inner(edit)?;
        debug_assert_eq!(next.check(), Ok(()), "edit broke an invariant");
        applied.changed = next != *self;
        *self = next;
        Ok(applied)
    }

    fn apply_inner(&mut self, edit: Edit) -> Result<Applied> {
        let mut out = Applied::default();
        match edit {
            Edit::AddTextClip {
                track,
                start,
                end,
                prompt,
            } => self.edit_add_text_clip(track, start, end, prompt, &mut out)?,
            Edit::AddStyleClip {
                lane,
                start,
                end,
                reference,
                strength,
            } => self.edit_add_style_clip(lane, start, end, reference, strength, &mut out)?,
            Edit::Move { ids, delta } => self.edit_move(ids, delta, &mut out)?,
            Edit::ResizeStart { id, new } => self.edit_resize_start(id, new)?,
            Edit::ResizeEnd { id, new } => self.edit_resize_end(id, new)?,
            Edit::SplitAt { ids, frame } => self.edit_split_at(ids, frame, &mut out)?,
            Edit::Duplicate { ids } => self.edit_duplicate(ids, &mut out)?,
            Edit::Paste { clips, at } => self.edit_paste(clips, at, &mut out)?,
            Edit::Delete { ids } => self.edit_delete(ids, &mut out)?,
            Edit::SetPrompt { id, prompt } => self.edit_set_prompt(id, prompt)?,
            Edit::SetStrength { ids, strength } => self.edit_set_strength(ids, strength)?,
            Edit::SetReference { ids, reference } => self.edit_set_reference(ids, reference)?,
            Edit::MoveToLane { ids, lane } => self.edit_move_to_lane(ids, lane)?,
            Edit::SetMute { lane, muted } => *self.flags_mut(lane)?.0 = muted,
            Edit::SetSolo { lane, solo } => *self.flags_mut(lane)?.1 = solo,
            Edit::AddTextTrack { name } => self.text_tracks.push(TextTrack::new(name)),
            Edit::RemoveTextTrack { index } => self.edit_remove_text_track(index, &mut out)?,
            Edit::RenameTextTrack { index, name } => self.edit_rename_text_track(index, name)?,
            Edit::SetLoop { region } => self.edit_set_loop(region)?,
            Edit::SetLock { start, end, locked } => self.edit_set_lock(start, end, locked)?,
            Edit::SetBlend { id, frames } => self.edit_set_blend(id, frames)?,
            Edit::AddMarker { frame, name } => self.edit_add_marker(frame, name)?,
            Edit::RemoveMarker { frame } => self.edit_remove_marker(frame)?,
            Edit::RenameMarker { frame, name } => self.edit_rename_marker(frame, name)?,
            Edit::MoveMarker { from, to } => self.edit_move_marker(from, to)?,
            Edit::SetLength { frames } => self.edit_set_length(frames, &mut out)?,
            Edit::SetSampler(s) => {
                s.validate().map_err(EditError::Invalid)?;
                self.sampler = s;
            }
        }
        Ok(out)
    }

    /// All ids must exist; returns them as a set.
    fn known(&self, ids: &[ClipId]) -> Result<HashSet<ClipId>> {
        let all: HashSet<ClipId> = self.clip_ids().into_iter().collect();
        for id in ids {
            if !all.contains(id) {
                return Err(EditError::UnknownClip(*id));
            }
        }
        Ok(ids.iter().copied().collect())
    }

    fn style_clips_of(&mut self, lane: LaneId) -> &mut Vec<StyleClip> {
        match lane {
            LaneId::Style => &mut self.style.clips,
            LaneId::Part(p) => &mut self.parts[p].clips,
            LaneId::Text(_) => unreachable!("callers check for text lanes"),
        }
    }

    fn style_targets(&mut self, ids: &[ClipId]) -> Result<Vec<&mut StyleClip>> {
        let set = self.known(ids)?;
        let mut found: Vec<&mut StyleClip> = self
            .style_clips_mut()
            .filter(|c| set.contains(&c.id))
            .collect();
        if found.len() != set.len() {
            let have: HashSet<ClipId> = found.iter().map(|c| c.id).collect();
            let id = *set.iter().find(|id| !have.contains(id)).expect("missing");
            return Err(EditError::NotStyle(id));
        }
        found.sort_by_key(|c| c.id);
        Ok(found)
    }

    fn flags_mut(&mut self, lane: LaneId) -> Result<(&mut bool, &mut bool)> {
        match lane {
            LaneId::Text(i) => self
                .text_tracks
                .get_mut(i)
                .map(|t| (&mut t.muted, &mut t.solo))
                .ok_or(EditError::UnknownLane(lane)),
            LaneId::Style => Ok((&mut self.style.muted, &mut self.style.solo)),
            LaneId::Part(p) => {
                let t = &mut self.parts[p];
                Ok((&mut t.muted, &mut t.solo))
            }
        }
    }
}
