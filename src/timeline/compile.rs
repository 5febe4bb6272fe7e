//! Compile the document into plain condition intervals, the input the inference Score is built from
//! (references, not codes: encoding the style clips is the inference side's job).
//!
//! Mute/solo: a lane is active when it is not muted and either no lane of its group is soloed or it is
//! soloed itself (mute wins over solo). Groups: the text tracks; the style lanes (whole body + parts).
//! Text tracks are layers: where several active tracks have a clip, the lowest index (the top) wins.

use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::motion::rig::{BodyPart, PerPart};

use super::document::{StyleTrack, Timeline};
use crate::inference::SamplerSettings;

#[derive(Clone, Debug, PartialEq)]
pub struct TextInterval {
    pub start: u32,
    pub end: u32,
    pub prompt: String,
    /// Cross-fade from the prompt before, centred on `start` (frames; 0 = hard switch).
    pub blend_in: u32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct StyleInterval {
    pub start: u32,
    pub end: u32,
    /// The file to load: the clip's reference resolved against the project directory.
    pub reference: PathBuf,
    pub strength: f32,
    /// Cross-fade from the style before, centred on `start` (frames; 0 = hard switch).
    pub blend_in: u32,
}

/// Everything generation needs from the document. Intervals are sorted and never overlap.
#[derive(Clone, Debug, PartialEq)]
pub struct CompiledTimeline {
    pub frames: u32,
    pub fps: u32,
    pub sampler: SamplerSettings,
    pub text: Vec<TextInterval>,
    /// Whole-body style.
    pub style: Vec<StyleInterval>,
    /// Per part lane; only the lane's own clips (see [`Self::style_at`]).
    pub parts: PerPart<Vec<StyleInterval>>,
}

fn at<T, F: Fn(&T) -> (u32, u32)>(v: &[T], frame: u32, span: F) -> Option<&T> {
    let i = v.partition_point(|x| span(x).1 <= frame);
    v.get(i).filter(|x| span(x).0 <= frame)
}

impl CompiledTimeline {
    /// No text and no style clip anywhere: nothing for a take to follow (a new, empty project).
    pub fn is_blank(&self) -> bool {
        self.text.is_empty()
            && self.style.is_empty()
            && self.parts.iter().all(|(_, v)| v.is_empty())
    }

    /// The conditions without the style intervals whose file is in `missing`: those spans generate
    /// as if the clip were not there (a part lane falls back to the whole-body style), so one lost
    /// file does not stop the rest of the document.
    pub fn without_references(mut self, missing: &std::collections::HashSet<PathBuf>) -> Self {
        if missing.is_empty() {
            return self;
        }
        self.style.retain(|s| !missing.contains(&s.reference));
        for lane in self.parts.0.iter_mut() {
            lane.retain(|s| !missing.contains(&s.reference));
        }
        self
    }

    pub fn part(&self, p: BodyPart) -> &[StyleInterval] {
        &self.parts[p]
    }

    /// The prompt in force at `frame`.
    pub fn text_at(&self, frame: u32) -> Option<&TextInterval> {
        at(&self.text, frame, |t| (t.start, t.end))
    }

    /// The style in force for `part` at `frame`: the part's lane, falling back to the whole-body track,
    /// then to no style (DESIGN.md).
    pub fn style_at(&self, part: BodyPart, frame: u32) -> Option<&StyleInterval> {
        at(self.part(part), frame, |s| (s.start, s.end))
            .or_else(|| at(&self.style, frame, |s| (s.start, s.end)))
    }

    /// The conditions of one frame, comparable across compilations; `None` past the end.
    fn frame_key(&self, frame: u32) -> Option<FrameKey<'_>> {
        (frame < self.frames).then(|| FrameKey {
            text: self.text_at(frame).map(|t| t.prompt.as_str()),
            parts: BodyPart::ALL.map(|p| {
                self.style_at(p, frame)
                    .map(|s| (s.reference.as_path(), s.strength))
            }),
        })
    }
}

#[derive(PartialEq)]
struct FrameKey<'a> {
    text: Option<&'a str>,
    parts: [Option<(&'a Path, f32)>; 5],
}

fn active(muted: bool, solo: bool, any_solo: bool) -> bool {
    !muted && (solo || !any_solo)
}

impl Timeline {
    /// Compile with mute/solo applied. Deterministic: a pure function of the document.
    ///
    /// A lane is active when it is not muted and either no lane of its group is soloed or it is soloed
    /// itself (mute wins over solo). Groups: the text tracks; the style lanes (whole body + parts).
    /// Where several active text tracks have a clip, the lowest index (the top) wins.
    pub fn compile(&self) -> CompiledTimeline {
        let text_solo = self.text_tracks.iter().any(|t| t.solo);
        let style_solo = self.style.solo || self.parts.0.iter().any(|t| t.solo);

        // Text: per frame, the top active track's clip; then run-length encode by clip identity, so a
        // clip partly covered by a higher track yields its visible pieces.
        let mut owner: Vec<Option<(usize, usize)>> = vec![None; self.frames as usize];
        for (ti, t) in self.text_tracks.iter().enumerate().rev() {
            if !active(t.muted, t.solo, text_solo) {
                continue;
            }
            for (ci, c) in t.clips.iter().enumerate() {
                for o in &mut owner[c.start as usize..c.end as usize] {
                    *o = Some((ti, ci));
                }
            }
        }
        let mut text = Vec::new();
        let mut f = 0;
        while f < owner.len() {
            let o = owner[f];
            let mut g = f + 1;
            while g < owner.len() && owner[g] == o {
                g += 1;
            }
            if let Some((ti, ci)) = o {
                let clip = &self.text_tracks[ti].clips[ci];
                text.push(TextInterval {
                    start: f as u32,
                    end: g as u32,
                    prompt: clip.prompt.clone(),
                    // A clip's blend belongs to its own start, not to a run another track cut.
                    blend_in: if clip.start == f as u32 {
                        clip.blend_in
                    } else {
                        0
                    },
                });
            }
            f = g;
        }

        let style_of = |t: &StyleTrack| -> Vec<StyleInterval> {
            if !active(t.muted, t.solo, style_solo) {
                return Vec::new();
            }
            t.clips
                .iter()
                .map(|c| StyleInterval {
                    start: c.start,
                    end: c.end,
                    reference: self.resolve_reference(&c.reference),
                    strength: c.strength,
                    blend_in: c.blend_in,
                })
                .collect()
        };
        CompiledTimeline {
            frames: self.frames,
            fps: self.fps,
            sampler: self.sampler,
            text,
            style: style_of(&self.style),
            parts: self.parts.map(|_, t| style_of(t)),
        }
    }
}

/// Frames whose conditions (prompt, or any part's resolved style and strength) differ between two
/// compilations, as one covering range; `None` when nothing differs. Frames that exist in only one
/// count as changed. Sampler settings are not per-frame conditions: compare `a.sampler != b.sampler`
/// to decide on a full regeneration.
pub fn changed_range(old: &CompiledTimeline, new: &CompiledTimeline) -> Option<Range<usize>> {
    let n = old.frames.max(new.frames);
    let differs = |f: u32| old.frame_key(f) != new.frame_key(f);
    let first = (0..n).find(|&f| differs(f))?;
    let last = (first..n).rev().find(|&f| differs(f)).unwrap_or(first);
    Some(first as usize..last as usize + 1)
}
