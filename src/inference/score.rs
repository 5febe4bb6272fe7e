//! The Score: timeline intervals compiled into per-latent-token conditions (DESIGN.md "Text and style
//! are per latent token"). The denoiser only ever sees a Score, so everything the timeline means —
//! which prompt is in force, which clip drives which body part, how strongly — is decided here, once,
//! in plain data that tests can check without a network.
//!
//! Rules, in one place:
//! - **Tokens.** Latent token `k` covers frames `[4k, 4k+4)`; `tokens = ceil(frames / 4)`.
//! - **Assignment.** Each token is sampled at one frame, `min(4k + 2, frames - 1)`: an interval
//!   `[start, end)` is in force at token `k` when it contains that frame. Back-to-back intervals thus
//!   split the tokens with no gap and no overlap; a 2–2 split of a token goes to the later interval;
//!   an interval shorter than a token may claim none. The last, partial token samples its last real
//!   frame so that an interval running to the end always reaches it.
//! - **Overlap.** Within one track (text, whole-body style, or one part lane) the interval later in
//!   the list wins where intervals overlap (the timeline lists later-added clips last, on top).
//! - **Style per part.** For each of the six code slots ([`StyleSlot::ALL`], the networks' order) the
//!   clip in force on that slot's lane ([`lane_of`]) wins, else the whole-body style track, else "no style" (masked, null code).
//! - **Strength.** `null + strength · (code − null)`: 1 is the clip's code, 0 is "no style" (masked,
//!   exactly as if no clip were in force on that track — but it still overrides the fallback, so a
//!   strength-0 clip on a lane removes style from that part). Values above 1 extrapolate.
//! - **Bad input.** Intervals are clamped to `[0, frames)` (a clip dragged past either end of the
//!   timeline keeps the part inside it); intervals with `end <= start`, non-finite or negative
//!   strength, non-finite codes and `frames == 0` are rejected with a [`ScoreError`] naming the track
//!   and index. Nothing panics.

use crate::model::text::{TextEmbedding, TEXT_DIM};
use crate::motion::rig::{BodyPart, PerPart};
use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use crate::model::FRAMES_PER_TOKEN;
/// Width of a style code.
pub const STYLE_DIM: usize = 384;
/// Width of one body part's slice of a style code.
pub const PART_DIM: usize = 64;
/// Number of slices in a style code.
pub const NUM_STYLE_PARTS: usize = crate::model::config::STYLE_SLOTS;

/// The slots of a style code are the networks' own [`StyleSlot`]s, in [`StyleSlot::ALL`] order
/// (`[LeftLeg, RightLeg, Spine, LeftArm, RightArm, Root]`): the Score must lay codes out exactly as
/// the style encoder emits them and SAM reads them, so there is no second table here. A lane drives
/// the slots [`StyleSlot::for_part`] gives it (`legs` → both leg slots, `root` → the root slot).
pub use crate::model::style::StyleSlot;

/// The range of `slot` within a 384-wide code.
pub fn slot_range(slot: StyleSlot) -> Range<usize> {
    slot.index() * PART_DIM..(slot.index() + 1) * PART_DIM
}

/// The timeline lane that drives `slot` (the inverse of [`StyleSlot::for_part`]).
pub fn lane_of(slot: StyleSlot) -> BodyPart {
    BodyPart::ALL
        .into_iter()
        .find(|p| StyleSlot::for_part(*p).contains(&slot))
        .expect("every style slot belongs to one body-part lane")
}

/// A 384-d style code: six 64-d slices in [`StyleSlot::ALL`] order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StyleCode(pub [f32; STYLE_DIM]);

impl StyleCode {
    /// The null code, "no style": zero, the mean of the style VAE's N(0, I) prior.
    pub const NULL: StyleCode = StyleCode([0.0; STYLE_DIM]);

    pub fn part(&self, slot: StyleSlot) -> &[f32] {
        &self.0[slot_range(slot)]
    }
}

impl Default for StyleCode {
    fn default() -> Self {
        Self::NULL
    }
}

/// A prompt in force over frames `[start, end)`.
#[derive(Clone, Debug, PartialEq)]
pub struct TextInterval {
    pub start: i64,
    pub end: i64,
    pub prompt: String,
    /// Frames over which the prompt before cross-fades into this one, centred on `start` (0: a
    /// hard switch).
    pub blend_in: i64,
}

/// A style reference in force over frames `[start, end)`, scaled by `strength` (1 = as is, 0 = none).
/// `C` is the reference: a [`StyleCode`] in a [`ScoreInput`], a clip path in a [`ClipScoreInput`].
#[derive(Clone, Debug, PartialEq)]
pub struct StyleInterval<C = StyleCode> {
    pub start: i64,
    pub end: i64,
    pub code: C,
    pub strength: f32,
    /// Frames over which the style before cross-fades into this one, centred on `start` (0: a hard
    /// switch).
    pub blend_in: i64,
}

/// One style lane per body part.
pub type PartLanes<C = StyleCode> = PerPart<Vec<StyleInterval<C>>>;

/// What the timeline compiles into: plain intervals over `frames` frames, style given as codes.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ScoreInput {
    pub frames: usize,
    pub text: Vec<TextInterval>,
    /// The whole-body style track.
    pub style: Vec<StyleInterval>,
    pub parts: PartLanes,
}

/// Like [`ScoreInput`] but with style given as clip paths (the project file's form);
/// [`ClipScoreInput::resolve`] turns the paths into codes through a [`StyleCoder`].
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ClipScoreInput {
    pub frames: usize,
    pub text: Vec<TextInterval>,
    pub style: Vec<StyleInterval<PathBuf>>,
    pub parts: PartLanes<PathBuf>,
}

/// Sentence embeddings for prompts (the text encoder, or a fake in tests).
pub trait TextEmbedder {
    /// One unit-norm embedding per prompt, in order.
    fn embed(&mut self, prompts: &[&str]) -> anyhow::Result<Vec<TextEmbedding>>;
}

/// Style codes for reference clips (the style encoder, or a fake in tests).
pub trait StyleCoder {
    fn style_code(&mut self, clip: &Path) -> anyhow::Result<StyleCode>;
}

#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    #[error("the sequence has no frames")]
    NoFrames,
    #[error("{track}[{index}]: interval [{start}, {end}) is empty or inverted")]
    BadInterval {
        track: String,
        index: usize,
        start: i64,
        end: i64,
    },
    #[error("{track}[{index}]: strength {strength} must be finite and >= 0")]
    BadStrength {
        track: String,
        index: usize,
        strength: f32,
    },
    #[error("{track}[{index}]: style code has non-finite values")]
    BadCode { track: String, index: usize },
    #[error("text encoder: {0:#}")]
    Text(anyhow::Error),
    #[error("text encoder returned {got} embeddings for {expected} prompts")]
    TextCount { expected: usize, got: usize },
    #[error("style code of {}: {}", .clip.display(), crate::io::said_once(.source))]
    Style {
        clip: PathBuf,
        source: anyhow::Error,
    },
    #[error("token range {start}..{end} is outside 0..{tokens}")]
    SliceOutOfRange {
        start: usize,
        end: usize,
        tokens: usize,
    },
}

mod blend;
use blend::{blend_style, blend_text};

/// Per-latent-token conditions for the denoiser.
#[derive(Clone, Debug, PartialEq)]
pub struct Score {
    pub tokens: usize,
    /// `tokens × 384`, row-major; zero where `text_mask` is false.
    pub text: Vec<f32>,
    /// Per token: a prompt is in force.
    pub text_mask: Vec<bool>,
    /// `tokens × 384`, row-major, slots in [`StyleSlot::ALL`] order; the null code where masked.
    pub style: Vec<f32>,
    /// `tokens × 6`, row-major: slot `p` of token `k` carries style.
    pub style_mask: Vec<bool>,
    /// `tokens × 6`, row-major: the interval whose reference styles slot `p` of token `k` (where
    /// `style_mask` is set), so the worker can find the reference clip's posture statistics.
    pub style_source: Vec<Option<StyleSource>>,
}

/// Which input interval a token's slot takes its style from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StyleSource {
    /// `ScoreInput::style[i]`.
    Track(usize),
    /// `ScoreInput::parts[part][i]`.
    Lane(BodyPart, usize),
}

/// Number of latent tokens of a sequence of `frames` frames.
pub fn tokens_for_frames(frames: usize) -> usize {
    frames.div_ceil(FRAMES_PER_TOKEN)
}

/// The frame at which token `k` samples the timeline (see the module doc).
pub fn sample_frame(token: usize, frames: usize) -> usize {
    (token * FRAMES_PER_TOKEN + FRAMES_PER_TOKEN / 2).min(frames.saturating_sub(1))
}

/// Which interval of a track is in force at each token (`None` = none): later intervals win.
fn assign(
    track: &str,
    intervals: impl Iterator<Item = (i64, i64)>,
    frames: usize,
) -> Result<Vec<Option<usize>>, ScoreError> {
    let tokens = tokens_for_frames(frames);
    let mut out = vec![None; tokens];
    for (index, (start, end)) in intervals.enumerate() {
        if end <= start {
            return Err(ScoreError::BadInterval {
                track: track.to_string(),
                index,
                start,
                end,
            });
        }
        let (s, e) = (start.clamp(0, frames as i64), end.clamp(0, frames as i64));
        for (k, slot) in out.iter_mut().enumerate() {
            let f = sample_frame(k, frames) as i64;
            if s <= f && f < e {
                *slot = Some(index);
            }
        }
    }
    Ok(out)
}

fn check_style<C>(track: &str, intervals: &[StyleInterval<C>]) -> Result<(), ScoreError> {
    for (index, iv) in intervals.iter().enumerate() {
        if !iv.strength.is_finite() || iv.strength < 0.0 {
            return Err(ScoreError::BadStrength {
                track: track.to_string(),
                index,
                strength: iv.strength,
            });
        }
    }
    Ok(())
}

impl Score {
    /// Compile with the zero null code ([`StyleCode::NULL`]).
    pub fn compile(input: &ScoreInput, text: &mut dyn TextEmbedder) -> Result<Score, ScoreError> {
        Self::compile_with_null(input, text, &StyleCode::NULL)
    }

    /// Compile, scaling strengths toward `null` (pass the denoiser's learned null style if it has one,
    /// so that a strength near 0 approaches what masked tokens get).
    pub fn compile_with_null(
        input: &ScoreInput,
        text: &mut dyn TextEmbedder,
        null: &StyleCode,
    ) -> Result<Score, ScoreError> {
        let frames = input.frames;
        if frames == 0 {
            return Err(ScoreError::NoFrames);
        }
        let tokens = tokens_for_frames(frames);

        // Text: one embedding call for the distinct prompts actually in force.
        let text_of = assign("text", input.text.iter().map(|t| (t.start, t.end)), frames)?;
        let mut prompts: Vec<&str> = Vec::new();
        let mut prompt_index: HashMap<&str, usize> = HashMap::new();
        for i in text_of.iter().flatten() {
            let p = input.text[*i].prompt.as_str();
            if !prompt_index.contains_key(p) {
                prompt_index.insert(p, prompts.len());
                prompts.push(p);
            }
        }
        let embeddings = if prompts.is_empty() {
            Vec::new()
        } else {
            text.embed(&prompts).map_err(ScoreError::Text)?
        };
        if embeddings.len() != prompts.len() {
            return Err(ScoreError::TextCount {
                expected: prompts.len(),
                got: embeddings.len(),
            });
        }
        let mut text_rows = vec![0.0; tokens * TEXT_DIM];
        let mut text_mask = vec![false; tokens];
        for (k, i) in text_of.iter().enumerate() {
            if let Some(i) = i {
                let e = &embeddings[prompt_index[input.text[*i].prompt.as_str()]];
                text_rows[k * TEXT_DIM..(k + 1) * TEXT_DIM].copy_from_slice(e);
                text_mask[k] = true;
            }
        }

        // Style: the whole-body track and each lane, then per slot lane → track → none.
        let mut tracks: Vec<(String, &[StyleInterval])> = vec![("style".into(), &input.style)];
        for part in BodyPart::ALL {
            tracks.push((format!("parts.{}", part.name()), &input.parts[part]));
        }
        for (name, ivs) in &tracks {
            check_style(name, ivs)?;
            for (index, iv) in ivs.iter().enumerate() {
                if iv.code.0.iter().any(|v| !v.is_finite()) {
                    return Err(ScoreError::BadCode {
                        track: name.clone(),
                        index,
                    });
                }
            }
        }
        let whole = assign(
            "style",
            input.style.iter().map(|s| (s.start, s.end)),
            frames,
        )?;
        let mut lanes = HashMap::new();
        for part in BodyPart::ALL {
            let lane = &input.parts[part];
            let name = format!("parts.{}", part.name());
            lanes.insert(
                part,
                (
                    lane,
                    assign(&name, lane.iter().map(|s| (s.start, s.end)), frames)?,
                ),
            );
        }

        let mut style = Vec::with_capacity(tokens * STYLE_DIM);
        let mut style_mask = Vec::with_capacity(tokens * NUM_STYLE_PARTS);
        let mut style_source = Vec::with_capacity(tokens * NUM_STYLE_PARTS);
        for k in 0..tokens {
            for slot in StyleSlot::ALL {
                let part = lane_of(slot);
                let (lane, in_lane) = &lanes[&part];
                let in_force = match in_lane[k] {
                    Some(i) => Some((&lane[i], StyleSource::Lane(part, i))),
                    None => whole[k].map(|i| (&input.style[i], StyleSource::Track(i))),
                };
                let r = slot_range(slot);
                style_source.push(in_force.filter(|(iv, _)| iv.strength > 0.0).map(|(_, s)| s));
                match in_force.map(|(iv, _)| iv) {
                    Some(iv) if iv.strength > 0.0 => {
                        let s = iv.strength;
                        style.extend(
                            iv.code.0[r.clone()]
                                .iter()
                                .zip(&null.0[r])
                                .map(|(c, n)| n + s * (c - n)),
                        );
                        style_mask.push(true);
                    }
                    _ => {
                        style.extend_from_slice(&null.0[r]);
                        style_mask.push(false);
                    }
                }
            }
        }

        blend_text(input, &text_of, &mut text_rows, frames);
        blend_style(input, &style_source, &mut style, frames);
        Ok(Score {
            tokens,
            text: text_rows,
            text_mask,
            style,
            style_mask,
            style_source,
        })
    }

    /// Text embedding of token `k` (zeros where masked).
    pub fn text_at(&self, k: usize) -> &[f32] {
        &self.text[k * TEXT_DIM..(k + 1) * TEXT_DIM]
    }

    /// Style code of token `k`.
    pub fn style_at(&self, k: usize) -> &[f32] {
        &self.style[k * STYLE_DIM..(k + 1) * STYLE_DIM]
    }

    /// Whether `slot` of token `k` carries style.
    pub fn has_part_style(&self, k: usize, slot: StyleSlot) -> bool {
        self.style_mask[k * NUM_STYLE_PARTS + slot.index()]
    }

    /// Per token: any slot carries style.
    pub fn style_token_mask(&self) -> Vec<bool> {
        self.style_mask
            .chunks(NUM_STYLE_PARTS)
            .map(|c| c.iter().any(|&b| b))
            .collect()
    }

    /// The tokens in `range` as a Score of their own (for chunked or partial regeneration).
    pub fn slice(&self, range: Range<usize>) -> Result<Score, ScoreError> {
        if range.start > range.end || range.end > self.tokens {
            return Err(ScoreError::SliceOutOfRange {
                start: range.start,
                end: range.end,
                tokens: self.tokens,
            });
        }
        let r = range.clone();
        Ok(Score {
            tokens: r.len(),
            text: self.text[r.start * TEXT_DIM..r.end * TEXT_DIM].to_vec(),
            text_mask: self.text_mask[r.clone()].to_vec(),
            style: self.style[r.start * STYLE_DIM..r.end * STYLE_DIM].to_vec(),
            style_mask: self.style_mask[r.start * NUM_STYLE_PARTS..r.end * NUM_STYLE_PARTS]
                .to_vec(),
            style_source: self.style_source[r.start * NUM_STYLE_PARTS..r.end * NUM_STYLE_PARTS]
                .to_vec(),
        })
    }

    fn token_eq(&self, other: &Score, k: usize) -> bool {
        self.text_mask[k] == other.text_mask[k]
            && self.text_at(k) == other.text_at(k)
            && self.style_at(k) == other.style_at(k)
            && self.style_mask[k * NUM_STYLE_PARTS..(k + 1) * NUM_STYLE_PARTS]
                == other.style_mask[k * NUM_STYLE_PARTS..(k + 1) * NUM_STYLE_PARTS]
    }

    /// The smallest token range outside which the two scores are equal, `None` if they are equal
    /// everywhere. Tokens present in only one score (lengths differ) count as different, so the range
    /// then runs to the longer length. The app regenerates this range (plus the denoiser's halo).
    pub fn diff(&self, other: &Score) -> Option<Range<usize>> {
        let common = self.tokens.min(other.tokens);
        let longest = self.tokens.max(other.tokens);
        let first = (0..common)
            .find(|&k| !self.token_eq(other, k))
            .unwrap_or(common);
        if first == longest {
            return None;
        }
        let end = if self.tokens != other.tokens {
            longest
        } else {
            (first..common)
                .rev()
                .find(|&k| !self.token_eq(other, k))
                .map_or(first, |k| k + 1)
        };
        Some(first..end)
    }
}

impl ClipScoreInput {
    /// Replace clip paths by codes, asking `coder` once per distinct path.
    pub fn resolve(&self, coder: &mut dyn StyleCoder) -> Result<ScoreInput, ScoreError> {
        let mut cache: HashMap<PathBuf, StyleCode> = HashMap::new();
        let mut code_of = |clip: &PathBuf| -> Result<StyleCode, ScoreError> {
            if let Some(c) = cache.get(clip) {
                return Ok(*c);
            }
            let c = coder.style_code(clip).map_err(|source| ScoreError::Style {
                clip: clip.clone(),
                source,
            })?;
            cache.insert(clip.clone(), c);
            Ok(c)
        };
        let mut convert =
            |ivs: &[StyleInterval<PathBuf>]| -> Result<Vec<StyleInterval>, ScoreError> {
                ivs.iter()
                    .map(|iv| {
                        Ok(StyleInterval {
                            start: iv.start,
                            end: iv.end,
                            code: code_of(&iv.code)?,
                            strength: iv.strength,
                            blend_in: iv.blend_in,
                        })
                    })
                    .collect()
            };
        let style = convert(&self.style)?;
        let mut parts = PartLanes::default();
        for part in BodyPart::ALL {
            parts[part] = convert(&self.parts[part])?;
        }
        Ok(ScoreInput {
            frames: self.frames,
            text: self.text.clone(),
            style,
            parts,
        })
    }
}
/// The shipped text encoder embeds the Score's prompts.
impl TextEmbedder for crate::model::text::TextEncoder {
    fn embed(&mut self, prompts: &[&str]) -> anyhow::Result<Vec<TextEmbedding>> {
        Ok(self.encode(prompts)?)
    }
}
