//! One method per [`Edit`], and the lane arithmetic they share (gaps, bounds, sorted insertion).

use super::*;

impl Timeline {
    /// [`Edit::AddTextClip`].
    pub(super) fn edit_add_text_clip(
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
                blend_in: 0,
            },
        );
        out.created.push(id);
        Ok(())
    }

    /// [`Edit::AddStyleClip`].
    pub(super) fn edit_add_style_clip(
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
                blend_in: 0,
            },
        );
        out.created.push(id);
        Ok(())
    }

    /// [`Edit::Move`].
    pub(super) fn edit_move(
        &mut self,
        ids: Vec<ClipId>,
        delta: i64,
        out: &mut Applied,
    ) -> Result<()> {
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
    pub(super) fn edit_resize_start(&mut self, id: ClipId, new: i64) -> Result<()> {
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
    pub(super) fn edit_resize_end(&mut self, id: ClipId, new: i64) -> Result<()> {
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
    pub(super) fn edit_split_at(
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
    pub(super) fn edit_duplicate(&mut self, ids: Vec<ClipId>, out: &mut Applied) -> Result<()> {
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
    pub(super) fn edit_delete(&mut self, ids: Vec<ClipId>, out: &mut Applied) -> Result<()> {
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
    pub(super) fn edit_set_prompt(&mut self, id: ClipId, prompt: String) -> Result<()> {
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
    pub(super) fn edit_set_strength(&mut self, ids: Vec<ClipId>, strength: f32) -> Result<()> {
        let strength = check_strength(strength)?;
        for c in self.style_targets(&ids)? {
            c.strength = strength;
        }
        Ok(())
    }

    /// [`Edit::SetReference`].
    pub(super) fn edit_set_reference(
        &mut self,
        ids: Vec<ClipId>,
        reference: PathBuf,
    ) -> Result<()> {
        let reference = self.normalize_reference(reference);
        for c in self.style_targets(&ids)? {
            c.reference = reference.clone();
        }
        Ok(())
    }

    /// [`Edit::MoveToLane`].
    pub(super) fn edit_move_to_lane(&mut self, ids: Vec<ClipId>, lane: LaneId) -> Result<()> {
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
    pub(super) fn edit_remove_text_track(&mut self, index: usize, out: &mut Applied) -> Result<()> {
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
    pub(super) fn edit_rename_text_track(&mut self, index: usize, name: String) -> Result<()> {
        self.text_tracks
            .get_mut(index)
            .ok_or(EditError::UnknownLane(LaneId::Text(index)))?
            .name = name;
        Ok(())
    }

    /// [`Edit::SetLoop`].
    pub(super) fn edit_set_loop(&mut self, region: Option<(u32, u32)>) -> Result<()> {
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

    /// [`Edit::SetBlend`].
    pub(super) fn edit_set_blend(&mut self, id: ClipId, frames: u32) -> Result<()> {
        let frames = frames.min(super::super::MAX_BLEND);
        for t in &mut self.text_tracks {
            if let Some(c) = t.clips.iter_mut().find(|c| c.id == id) {
                c.blend_in = frames;
                return Ok(());
            }
        }
        for c in self.style_clips_mut() {
            if c.id == id {
                c.blend_in = frames;
                return Ok(());
            }
        }
        Err(EditError::UnknownClip(id))
    }

    /// [`Edit::SetLock`]: per frame locked or not, then back to sorted disjoint ranges.
    pub(super) fn edit_set_lock(&mut self, start: u32, end: u32, locked: bool) -> Result<()> {
        let (s, e) = (start.min(end), start.max(end).min(self.frames));
        if s >= e {
            return Err(EditError::Invalid(format!(
                "locked range [{s}, {e}) is empty within {} frames",
                self.frames
            )));
        }
        let mut on = vec![false; self.frames as usize];
        for &(a, b) in &self.locks {
            on[a as usize..b as usize].fill(true);
        }
        on[s as usize..e as usize].fill(locked);
        self.locks.clear();
        let mut f = 0;
        while f < on.len() {
            if on[f] {
                let a = f;
                while f < on.len() && on[f] {
                    f += 1;
                }
                self.locks.push((a as u32, f as u32));
            } else {
                f += 1;
            }
        }
        Ok(())
    }

    /// [`Edit::SetLength`].
    pub(super) fn edit_set_length(&mut self, frames: u32, out: &mut Applied) -> Result<()> {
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
        self.locks = self
            .locks
            .iter()
            .filter_map(|&(s, e)| {
                let e = e.min(frames);
                (s < e).then_some((s, e))
            })
            .collect();
        self.markers.retain(|m| m.frame <= frames);
        Ok(())
    }
}

pub(super) fn check_strength(s: f32) -> Result<f32> {
    if !s.is_finite() {
        return Err(EditError::Invalid(format!("strength {s} is not a number")));
    }
    Ok(s.clamp(0.0, MAX_STRENGTH))
}

/// Clamp `[start, end)` to the timeline and to the free gap containing `start`.
pub(super) fn fit_in_gap<C: Span>(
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

pub(super) fn insert_sorted<C: Span>(clips: &mut Vec<C>, c: C) {
    let i = clips.partition_point(|o| o.start() < c.start());
    clips.insert(i, c);
}

/// The range of deltas the moving clips of one lane can take without touching a clip that stays.
pub(super) fn move_bounds<C: Span>(
    clips: &[C],
    moving: &HashSet<ClipId>,
    frames: i64,
) -> (i64, i64) {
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
pub(super) fn copies_fit<C: Span>(
    clips: &[C],
    set: &HashSet<ClipId>,
    off: i64,
    frames: i64,
) -> bool {
    clips.iter().filter(|c| set.contains(&c.id())).all(|c| {
        let (s, e) = (i64::from(c.start()) + off, i64::from(c.end()) + off);
        s >= 0
            && e <= frames
            && clips
                .iter()
                .all(|o| e <= i64::from(o.start()) || s >= i64::from(o.end()))
    })
}

pub(super) fn take_ids<C: Span>(clips: &mut Vec<C>, set: &HashSet<ClipId>, out: &mut Vec<C>) {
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
pub(super) fn put_all<C: Span>(
    clips: &mut Vec<C>,
    new: Vec<C>,
) -> std::result::Result<(), (u32, u32)> {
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
