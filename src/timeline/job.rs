//! The adapter from a compiled timeline to an inference job: the app and `flexmogen generate
//! PROJECT.json` both start generation here, so a project generates the same in both.

use std::path::PathBuf;

use crate::inference::score::{ClipScoreInput, PartLanes, StyleInterval, TextInterval};
use crate::inference::worker::{JobInput, JobRequest, PreviewEvery};
use crate::motion::rig::BodyPart;

use super::compile::{self, CompiledTimeline};

impl CompiledTimeline {
    /// A job for this timeline with its own sampler settings and a preview every 10 steps.
    pub fn job(&self) -> JobRequest {
        JobRequest {
            input: JobInput::Clips(self.score_input()),
            sampler: self.sampler,
            preview_every: PreviewEvery::Steps(10),
            regenerate: None,
        }
    }

    /// The Score input: the intervals with the resolved reference paths; the clip strength passes
    /// through.
    pub fn score_input(&self) -> ClipScoreInput {
        let style = |v: &[compile::StyleInterval]| -> Vec<StyleInterval<PathBuf>> {
            v.iter()
                .map(|s| StyleInterval {
                    start: i64::from(s.start),
                    end: i64::from(s.end),
                    code: s.reference.clone(),
                    strength: s.strength,
                    blend_in: i64::from(s.blend_in),
                })
                .collect()
        };
        let mut parts = PartLanes::default();
        for p in BodyPart::ALL {
            parts[p] = style(self.part(p));
        }
        ClipScoreInput {
            frames: self.frames as usize,
            text: self
                .text
                .iter()
                .map(|t| TextInterval {
                    start: i64::from(t.start),
                    end: i64::from(t.end),
                    prompt: t.prompt.clone(),
                    blend_in: i64::from(t.blend_in),
                })
                .collect(),
            style: style(&self.style),
            parts,
        }
    }
}
