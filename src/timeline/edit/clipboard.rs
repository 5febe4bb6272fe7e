//! Copy and paste of clips: a copy keeps each clip's lane, span and settings, with its reference
//! resolved, so that it pastes into this document or another one (after File > New or Open).

use super::ops::insert_sorted;
use super::{Applied, EditError, Result};
use crate::timeline::document::{ClipRef, LaneId, Span, StyleClip, TextClip, Timeline};
use crate::timeline::ClipId;

/// A clip as copied: its lane and its data (ids are given anew on paste).
#[derive(Clone, Debug, PartialEq)]
pub enum CopiedClip {
    /// On text track `usize`.
    Text(usize, TextClip),
    /// On the whole-body or a part lane; the reference is an absolute path.
    Style(LaneId, StyleClip),
}

impl CopiedClip {
    fn lane(&self) -> LaneId {
        match self {
            CopiedClip::Text(t, _) => LaneId::Text(*t),
            CopiedClip::Style(l, _) => *l,
        }
    }

    fn span(&self) -> (u32, u32) {
        match self {
            CopiedClip::Text(_, c) => (c.start, c.end),
            CopiedClip::Style(_, c) => (c.start, c.end),
        }
    }
}

impl Timeline {
    /// The clips `ids` as the clipboard keeps them, in timeline order (unknown ids are skipped).
    pub fn copy_clips(&self, ids: &[ClipId]) -> Vec<CopiedClip> {
        let mut out: Vec<CopiedClip> = self
            .clip_ids()
            .into_iter()
            .filter(|id| ids.contains(id))
            .filter_map(|id| self.clip(id))
            .map(|(lane, clip)| match (lane, clip) {
                (LaneId::Text(t), ClipRef::Text(c)) => CopiedClip::Text(t, c.clone()),
                (lane, ClipRef::Style(c)) => {
                    let mut c = c.clone();
                    c.reference = self.resolve_reference(&c.reference);
                    CopiedClip::Style(lane, c)
                }
                (lane, ClipRef::Text(c)) => CopiedClip::Text(
                    match lane {
                        LaneId::Text(t) => t,
                        _ => 0,
                    },
                    c.clone(),
                ),
            })
            .collect();
        out.sort_by_key(|c| c.span().0);
        out
    }

    /// [`super::Edit::Paste`]: the copies on their own lanes, the earliest starting at `at`, all or
    /// none.
    pub(super) fn edit_paste(
        &mut self,
        clips: Vec<CopiedClip>,
        at: i64,
        out: &mut Applied,
    ) -> Result<()> {
        let Some(lo) = clips.iter().map(|c| c.span().0).min() else {
            return Err(EditError::Invalid("nothing to paste".into()));
        };
        let off = at.max(0) - i64::from(lo);
        let frames = i64::from(self.frames);
        // Every copy must fit where it lands before any is placed.
        for (i, c) in clips.iter().enumerate() {
            let lane = c.lane();
            let (s, e) = c.span();
            let (s, e) = (i64::from(s) + off, i64::from(e) + off);
            let room = EditError::NoRoom {
                lane,
                start: s,
                end: e,
            };
            if s < 0 || e > frames {
                return Err(room);
            }
            let free = |a: u32, b: u32| e <= i64::from(a) || s >= i64::from(b);
            let clear = match lane {
                LaneId::Text(t) => self
                    .text_tracks
                    .get(t)
                    .ok_or(EditError::UnknownLane(lane))?
                    .clips
                    .iter()
                    .all(|o| free(o.start, o.end)),
                _ => self
                    .style_lane(lane)
                    .ok_or(EditError::UnknownLane(lane))?
                    .clips
                    .iter()
                    .all(|o| free(o.start, o.end)),
            };
            let apart = clips[..i].iter().filter(|o| o.lane() == lane).all(|o| {
                let (a, b) = o.span();
                free((i64::from(a) + off) as u32, (i64::from(b) + off) as u32)
            });
            if !clear || !apart {
                return Err(room);
            }
        }
        for c in clips {
            let id = self.alloc_id();
            match c {
                CopiedClip::Text(t, mut clip) => {
                    clip.id = id;
                    clip.set(
                        (i64::from(clip.start) + off) as u32,
                        (i64::from(clip.end) + off) as u32,
                    );
                    insert_sorted(&mut self.text_tracks[t].clips, clip);
                }
                CopiedClip::Style(lane, clip) => {
                    let clip = StyleClip {
                        id,
                        start: (i64::from(clip.start) + off) as u32,
                        end: (i64::from(clip.end) + off) as u32,
                        reference: self.normalize_reference(clip.reference),
                        ..clip
                    };
                    insert_sorted(self.style_clips_of(lane), clip);
                }
            }
            out.created.push(id);
        }
        Ok(())
    }
}
