//! Edit commands and how they change the document.
//!
//! **Overlap rule (Blender NLA-like clamping):** clips on one lane never overlap, and an edit never
//! pushes or trims a neighbour. A moved clip group stops at the first neighbour (or timeline edge) any of
//! its clips would touch; a resized edge stops at the neighbour's edge and at [`MIN_CLIP_FRAMES`]; an
//! added clip is clipped to the free gap its start lies in; duplicates go to the first place after the
//! originals where they all fit. Edits that cannot be done without an overlap (moving to a lane without
//! room, adding inside a clip) fail with an [`EditError`] and change nothing: every edit is atomic.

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
            Edit::SetLength { frames } => self.edit_set_length(frames, &mut out)?,
            Edit::SetSampler(s) => {
                s.validate().map_err(EditError::Invalid)?;
                self.sampler = s;
            }
        }
        Ok(out)
    }

    /// [`Edit::AddTextClip`].
    fn edit_add_text_clip(
        &mut self,
        track: usize,
        start: i64,
        end: i64,
        prompt: String,
        out: &mut Applied,
    ) -> Result<()> {
        let lane = LaneId::Text(track);
        let frames = self.frames;
        let t = self
            .text_tracks
            .get(track)
            .ok_or(EditError::UnknownLane(lane))?;
        let (s, e) = fit_in_gap(&t.clips, frames, lane, start, end)?;
        let id = self.alloc_id();
        insert_sorted(
            &mut self.text_tracks[track].clips,
            TextClip {
                id,
                start: s,
                end: e,
                prompt,
            },
        );
        out.created.push(id);
        Ok(())
    }

    /// [`Edit::AddStyleClip`].
    fn edit_add_style_clip(
        &mut self,
        lane: LaneId,
        start: i64,
        end: i64,
        reference: PathBuf,
        strength: f32,
        out: &mut Applied,
    ) -> Result<()> {
        if lane.is_text() {
            return Err(EditError::UnknownLane(lane));
        }
        let strength = check_strength(strength)?;
        let frames = self.frames;
        let clips = &self.style_lane(lane).expect("style lane").clips;
        let (s, e) = fit_in_gap(clips, frames, lane, start, end)?;
        let id = self.alloc_id();
        let reference = self.normalize_reference(reference);
        insert_sorted(
            self.style_clips_of(lane),
            StyleClip {
                id,
                start: s,
                end: e,
                reference,
                strength,
            },
        );
        out.created.push(id);
        Ok(())
    }

    /// [`Edit::Move`].
    fn edit_move(&mut self, ids: Vec<ClipId>, delta: i64, out: &mut Applied) -> Result<()> {
        let set = self.known(&ids)?;
        let frames = i64::from(self.frames);
        let (mut lo, mut hi) = (i64::MIN, i64::MAX);
        each_lane_mut!(self, |lane, clips| {
            let (l, h) = move_bounds(clips, &set, frames);
            lo = lo.max(l);
            hi = hi.min(h);
        });
        let d = delta.clamp(lo, hi);
        if d != 0 {
            each_lane_mut!(self, |lane, clips| {
                for c in clips.iter_mut().filter(|c| set.contains(&c.id())) {
                    let (s, e) = (i64::from(c.start()) + d, i64::from(c.end()) + d);
                    c.set(s as u32, e as u32);
                }
            });
        }
        out.delta = d;
        Ok(())
    }

    /// [`Edit::ResizeStart`].
    fn edit_resize_start(&mut self, id: ClipId, new: i64) -> Result<()> {
        self.known(&[id])?;
        each_lane_mut!(self, |lane, clips| {
            if let Some(i) = clips.iter().position(|c| c.id() == id) {
                let lo = if i > 0 { clips[i - 1].end() } else { 0 };
                let hi = clips[i].end() - MIN_CLIP_FRAMES;
                let s = new.clamp(i64::from(lo), i64::from(hi)) as u32;
                let e = clips[i].end();
                clips[i].set(s, e);
            }
        });
        Ok(())
    }

    /// [`Edit::ResizeEnd`].
    fn edit_resize_end(&mut self, id: ClipId, new: i64) -> Result<()> {
        self.known(&[id])?;
        let frames = self.frames;
        each_lane_mut!(self, |lane, clips| {
            if let Some(i) = clips.iter().position(|c| c.id() == id) {
                let lo = clips[i].start() + MIN_CLIP_FRAMES;
                let hi = clips.get(i + 1).map_or(frames, |n| n.start());
                let e = new.clamp(i64::from(lo), i64::from(hi)) as u32;
                let s = clips[i].start();
                clips[i].set(s, e);
            }
        });
        Ok(())
    }

    /// [`Edit::SplitAt`].
    fn edit_split_at(
        &mut self,
        ids: Option<Vec<ClipId>>,
        frame: u32,
        out: &mut Applied,
    ) -> Result<()> {
        let splittable =
            |(s, e): (u32, u32)| frame >= s + MIN_CLIP_FRAMES && frame + MIN_CLIP_FRAMES <= e;
        let targets: Vec<ClipId> = match ids {
            Some(ids) => {
                self.known(&ids)?;
                for &id in &ids {
                    let (_, c) = self.clip(id).expect("known");
                    if !splittable((c.start(), c.end())) {
                        return Err(EditError::CannotSplit { id, frame });
                    }
                }
                ids
            }
            None => {
                let v: Vec<ClipId> = self
                    .clips_at(frame)
                    .into_iter()
                    .filter(|&id| {
                        let (_, c) = self.clip(id).expect("listed");
                        splittable((c.start(), c.end()))
                    })
                    .collect();
                if v.is_empty() {
                    return Err(EditError::NothingToSplit(frame));
                }
                v
            }
        };
        let mut seen = HashSet::new();
        for id in targets {
            if !seen.insert(id) {
                continue;
            }
            let new_id = self.alloc_id();
            each_lane_mut!(self, |lane, clips| {
                if let Some(i) = clips.iter().position(|c| c.id() == id) {
                    let mut right = clips[i].clone();
                    right.set_id(new_id);
                    right.set(frame, clips[i].end());
                    let s = clips[i].start();
                    clips[i].set(s, frame);
                    clips.insert(i + 1, right);
                }
            });
            out.created.push(new_id);
        }
        Ok(())
    }

    /// [`Edit::Duplicate`].
    fn edit_duplicate(&mut self, ids: Vec<ClipId>, out: &mut Applied) -> Result<()> {
        let set = self.known(&ids)?;
        let frames = i64::from(self.frames);
        let (mut lo, mut hi) = (i64::MAX, i64::MIN);
        let mut candidates = Vec::new();
        each_lane_mut!(self, |lane, clips| {
            for c in clips.iter().filter(|c| set.contains(&c.id())) {
                lo = lo.min(i64::from(c.start()));
                hi = hi.max(i64::from(c.end()));
                for o in clips.iter() {
                    candidates.push(i64::from(o.end()) - i64::from(c.start()));
                }
            }
        });
        let span = hi - lo;
        candidates.push(span);
        candidates.retain(|&o| o >= span);
        candidates.sort_unstable();
        candidates.dedup();
        let fits = |tl: &mut Timeline, off: i64| {
            let mut ok = true;
            each_lane_mut!(tl, |lane, clips| {
                ok &= copies_fit(clips, &set, off, frames);
            });
            ok
        };
        let Some(off) = candidates.into_iter().find(|&o| fits(self, o)) else {
            return Err(EditError::NoRoom {
                lane: self.clip(ids[0]).expect("known").0,
                start: lo + span,
                end: hi + span,
            });
        };
        // Ids in the order given, so the caller can pair copies with originals.
        let mut order: Vec<ClipId> = Vec::new();
        for id in ids {
            if !order.contains(&id) {
                order.push(id);
            }
        }
        for id in order {
            let new_id = self.alloc_id();
            each_lane_mut!(self, |lane, clips| {
                if let Some(c) = clips.iter().find(|c| c.id() == id) {
                    let mut copy = c.clone();
                    copy.set_id(new_id);
                    copy.set(
                        (i64::from(c.start()) + off) as u32,
                        (i64::from(c.end()) + off) as u32,
                    );
                    insert_sorted(clips, copy);
                }
            });
            out.created.push(new_id);
        }
        Ok(())
    }

    /// [`Edit::Delete`].
    fn edit_delete(&mut self, ids: Vec<ClipId>, out: &mut Applied) -> Result<()> {
        let set = self.known(&ids)?;
        each_lane_mut!(self, |lane, clips| {
            clips.retain(|c| !set.contains(&c.id()));
        });
        let mut order: Vec<ClipId> = Vec::new();
        for id in ids {
            if !order.contains(&id) {
                order.push(id);
            }
        }
        out.removed = order;
        Ok(())
    }

    /// [`Edit::SetPrompt`].
    fn edit_set_prompt(&mut self, id: ClipId, prompt: String) -> Result<()> {
        self.known(&[id])?;
        let c = self
            .text_tracks
            .iter_mut()
            .flat_map(|t| t.clips.iter_mut())
            .find(|c| c.id == id)
            .ok_or(EditError::NotText(id))?;
        c.prompt = prompt;
        Ok(())
    }

    /// [`Edit::SetStrength`].
    fn edit_set_strength(&mut self, ids: Vec<ClipId>, strength: f32) -> Result<()> {
        let strength = check_strength(strength)?;
        for c in self.style_targets(&ids)? {
            c.strength = strength;
        }
        Ok(())
    }

    /// [`Edit::SetReference`].
    fn edit_set_reference(&mut self, ids: Vec<ClipId>, reference: PathBuf) -> Result<()> {
        let reference = self.normalize_reference(reference);
        for c in self.style_targets(&ids)? {
            c.reference = reference.clone();
        }
        Ok(())
    }

    /// [`Edit::MoveToLane`].
    fn edit_move_to_lane(&mut self, ids: Vec<ClipId>, lane: LaneId) -> Result<()> {
        let set = self.known(&ids)?;
        match lane {
            LaneId::Text(i) if i >= self.text_tracks.len() => {
                return Err(EditError::UnknownLane(lane))
            }
            _ => {}
        }
        for &id in &ids {
            let (from, _) = self.clip(id).expect("known");
            if from.is_text() != lane.is_text() {
                return Err(EditError::WrongLane { id, lane });
            }
        }
        let mut texts = Vec::new();
        let mut styles = Vec::new();
        for t in &mut self.text_tracks {
            take_ids(&mut t.clips, &set, &mut texts);
        }
        take_ids(&mut self.style.clips, &set, &mut styles);
        for p in crate::motion::rig::BodyPart::ALL {
            take_ids(&mut self.parts[p].clips, &set, &mut styles);
        }
        let ok = match lane {
            LaneId::Text(i) => put_all(&mut self.text_tracks[i].clips, texts),
            _ => put_all(self.style_clips_of(lane), styles),
        };
        if let Err((s, e)) = ok {
            return Err(EditError::NoRoom {
                lane,
                start: s.into(),
                end: e.into(),
            });
        }
        Ok(())
    }

    /// [`Edit::RemoveTextTrack`].
    fn edit_remove_text_track(&mut self, index: usize, out: &mut Applied) -> Result<()> {
        if index >= self.text_tracks.len() {
            return Err(EditError::UnknownLane(LaneId::Text(index)));
        }
        if self.text_tracks.len() == 1 {
            return Err(EditError::LastTextTrack);
        }
        let t = self.text_tracks.remove(index);
        out.removed = t.clips.iter().map(|c| c.id).collect();
        Ok(())
    }

    /// [`Edit::RenameTextTrack`].
    fn edit_rename_text_track(&mut self, index: usize, name: String) -> Result<()> {
        self.text_tracks
            .get_mut(index)
            .ok_or(EditError::UnknownLane(LaneId::Text(index)))?
            .name = name;
        Ok(())
    }

    /// [`Edit::SetLoop`].
    fn edit_set_loop(&mut self, region: Option<(u32, u32)>) -> Result<()> {
        self.loop_region = match region {
            None => None,
            Some((s, e)) => {
                let (s, e) = (s.min(e), s.max(e).min(self.frames));
                if s >= e {
                    return Err(EditError::Invalid(format!(
                        "loop region [{s}, {e}) is empty within {} frames",
                        self.frames
                    )));
                }
                Some((s, e))
            }
        };
        Ok(())
    }

    /// [`Edit::SetLength`].
    fn edit_set_length(&mut self, frames: u32, out: &mut Applied) -> Result<()> {
        if !(MIN_CLIP_FRAMES..=MAX_FRAMES).contains(&frames) {
            return Err(EditError::Invalid(format!(
                "length {frames} outside {MIN_CLIP_FRAMES}..={MAX_FRAMES} frames"
            )));
        }
        self.frames = frames;
        let mut removed = Vec::new();
        each_lane_mut!(self, |lane, clips| {
            for c in clips.iter_mut() {
                if c.end() > frames {
                    let s = c.start();
                    c.set(s, frames.max(s));
                }
            }
            clips.retain(|c| {
                let keep = c.end() >= c.start() + MIN_CLIP_FRAMES;
                if !keep {
                    removed.push(c.id());
                }
                keep
            });
        });
        out.removed = removed;
        self.loop_region = self.loop_region.and_then(|(s, e)| {
            let e = e.min(frames);
            (s < e).then_some((s, e))
        });
        Ok(())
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

fn check_strength(s: f32) -> Result<f32> {
    if !s.is_finite() {
        return Err(EditError::Invalid(format!("strength {s} is not a number")));
    }
    Ok(s.clamp(0.0, MAX_STRENGTH))
}

/// Clamp `[start, end)` to the timeline and to the free gap containing `start`.
fn fit_in_gap<C: Span>(
    clips: &[C],
    frames: u32,
    lane: LaneId,
    start: i64,
    end: i64,
) -> Result<(u32, u32)> {
    let no_room = || EditError::NoRoom { lane, start, end };
    let (a, b) = (start.min(end), start.max(end));
    let s = a.clamp(0, i64::from(frames)) as u32;
    let mut e = b.clamp(0, i64::from(frames)) as u32;
    if clips.iter().any(|c| c.start() <= s && s < c.end()) {
        return Err(no_room());
    }
    if let Some(next) = clips.iter().find(|c| c.start() >= s) {
        e = e.min(next.start());
    }
    if e < s + MIN_CLIP_FRAMES {
        return Err(no_room());
    }
    Ok((s, e))
}

fn insert_sorted<C: Span>(clips: &mut Vec<C>, c: C) {
    let i = clips.partition_point(|o| o.start() < c.start());
    clips.insert(i, c);
}

/// The range of deltas the moving clips of one lane can take without touching a clip that stays.
fn move_bounds<C: Span>(clips: &[C], moving: &HashSet<ClipId>, frames: i64) -> (i64, i64) {
    let (mut lo, mut hi) = (i64::MIN, i64::MAX);
    let mut left_wall = 0i64;
    for (i, c) in clips.iter().enumerate() {
        if !moving.contains(&c.id()) {
            left_wall = i64::from(c.end());
            continue;
        }
        let right_wall = clips[i + 1..]
            .iter()
            .find(|o| !moving.contains(&o.id()))
            .map_or(frames, |o| i64::from(o.start()));
        lo = lo.max(left_wall - i64::from(c.start()));
        hi = hi.min(right_wall - i64::from(c.end()));
    }
    (lo, hi)
}

/// Whether copies of the `set` clips of this lane, shifted by `off`, fit beside every existing clip.
fn copies_fit<C: Span>(clips: &[C], set: &HashSet<ClipId>, off: i64, frames: i64) -> bool {
    clips.iter().filter(|c| set.contains(&c.id())).all(|c| {
        let (s, e) = (i64::from(c.start()) + off, i64::from(c.end()) + off);
        s >= 0
            && e <= frames
            && clips
                .iter()
                .all(|o| e <= i64::from(o.start()) || s >= i64::from(o.end()))
    })
}

fn take_ids<C: Span>(clips: &mut Vec<C>, set: &HashSet<ClipId>, out: &mut Vec<C>) {
    let mut i = 0;
    while i < clips.len() {
        if set.contains(&clips[i].id()) {
            out.push(clips.remove(i));
        } else {
            i += 1;
        }
    }
}

/// Insert all clips, failing with the first interval that overlaps something.
fn put_all<C: Span>(clips: &mut Vec<C>, new: Vec<C>) -> std::result::Result<(), (u32, u32)> {
    for c in new {
        if clips
            .iter()
            .any(|o| c.end() > o.start() && c.start() < o.end())
        {
            return Err((c.start(), c.end()));
        }
        insert_sorted(clips, c);
    }
    Ok(())
}
