//! Training windows drawn from the feature store: random lengths (a multiple of one latent token),
//! normalized features, per-frame labels and caption indices, and joined pairs of clips so that switches of
//! content and style inside a sequence are in the training distribution (DESIGN.md, Transitions).

use super::captions::CAPTIONS;
use super::data_build::FeatureStore;
use crate::io::dataset::{Split, CONTENTS, STYLES};
use crate::motion::features::{self, FEATURE_DIM};

use crate::model::FRAMES_PER_TOKEN;

/// Deterministic, seedable generator (SplitMix64): training runs are reproducible and resumable.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = (self.uniform() as f64).max(1e-12);
        let u2 = self.uniform() as f64;
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }
}

/// Index of a caption in the flat caption table (all contents' paraphrases in order).
pub fn caption_table() -> Vec<(usize, &'static str)> {
    CAPTIONS
        .iter()
        .enumerate()
        .flat_map(|(c, caps)| caps.iter().map(move |s| (c, *s)))
        .collect()
}

/// One training sequence.
#[derive(Clone, Debug)]
pub struct Window {
    /// Normalized features, `frames × FEATURE_DIM`.
    pub x: Vec<f32>,
    pub frames: usize,
    /// Per frame: content label, style label, caption index into [`caption_table`], source clip index.
    pub content: Vec<usize>,
    pub style: Vec<usize>,
    pub caption: Vec<usize>,
    pub clip: Vec<usize>,
}

#[derive(Clone, Debug)]
pub struct SamplerConfig {
    pub min_frames: usize,
    pub max_frames: usize,
    /// Share of windows that join two clips.
    pub pair_prob: f32,
    /// Crossfade length between the two halves of a pair, in frames.
    pub blend_frames: usize,
    /// Share of pairs whose second clip performs the same content in another style: only the style
    /// changes, as when a style lane switches under one prompt (the app; the evaluation's switch).
    pub same_content_prob: f32,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        SamplerConfig {
            min_frames: 32,
            max_frames: 200,
            pair_prob: 0.3,
            blend_frames: 8,
            same_content_prob: 0.0,
        }
    }
}

pub struct Sampler<'a> {
    pub store: &'a FeatureStore,
    pub cfg: SamplerConfig,
    /// Clips allowed (the training split).
    pub clips: Vec<usize>,
    /// `clips` grouped by (content, style): the same-content pairs and the references draw from a
    /// few groups instead of filtering every clip per window.
    by_pair: Vec<Vec<Vec<usize>>>,
    caption_start: Vec<usize>,
}

/// A uniform draw from the union of `groups` (None when all are empty).
fn pick<'g>(groups: impl Iterator<Item = &'g Vec<usize>> + Clone, rng: &mut Rng) -> Option<usize> {
    let total: usize = groups.clone().map(Vec::len).sum();
    if total == 0 {
        return None;
    }
    let mut k = rng.below(total);
    for g in groups {
        if k < g.len() {
            return Some(g[k]);
        }
        k -= g.len();
    }
    None
}

impl<'a> Sampler<'a> {
    /// Windows of the training split only.
    pub fn new(store: &'a FeatureStore, cfg: SamplerConfig) -> Sampler<'a> {
        Self::with_splits(store, cfg, &[Split::Train])
    }

    /// Windows of the given splits (the evaluators also see the held-out pairs, never the held-out takes).
    pub fn with_splits(
        store: &'a FeatureStore,
        cfg: SamplerConfig,
        splits: &[Split],
    ) -> Sampler<'a> {
        let clips = store
            .index
            .clips
            .iter()
            .enumerate()
            .filter(|(_, e)| splits.contains(&e.split) && e.frames >= FRAMES_PER_TOKEN * 2)
            .map(|(i, _)| i)
            .collect::<Vec<usize>>();
        let mut by_pair = vec![vec![Vec::new(); STYLES.len()]; CONTENTS.len()];
        for &i in &clips {
            let e = &store.index.clips[i];
            by_pair[e.content][e.style].push(i);
        }
        let mut caption_start = Vec::new();
        let mut acc = 0;
        for caps in CAPTIONS.iter() {
            caption_start.push(acc);
            acc += caps.len();
        }
        Sampler {
            store,
            cfg,
            clips,
            by_pair,
            caption_start,
        }
    }

    /// A window length: uniform in [min, max], rounded down to whole tokens.
    pub fn length(&self, rng: &mut Rng) -> usize {
        let span = self.cfg.max_frames.saturating_sub(self.cfg.min_frames) + 1;
        let n = self.cfg.min_frames + rng.below(span);
        (n / FRAMES_PER_TOKEN).max(2) * FRAMES_PER_TOKEN
    }

    fn random_caption(&self, content: usize, rng: &mut Rng) -> usize {
        self.caption_start[content] + rng.below(CAPTIONS[content].len())
    }

    /// `frames` rows of clip `clip` starting at a random offset (clips shorter than that are looped by
    /// holding their last frame still, velocities zeroed).
    fn take(&self, clip: usize, frames: usize, rng: &mut Rng) -> Vec<f32> {
        let rows = self.store.clip(clip);
        let n = rows.len() / FEATURE_DIM;
        let start = if n > frames {
            rng.below(n - frames + 1)
        } else {
            0
        };
        let mut out = Vec::with_capacity(frames * FEATURE_DIM);
        for f in 0..frames {
            let r = (start + f).min(n - 1);
            let mut row = rows[r * FEATURE_DIM..(r + 1) * FEATURE_DIM].to_vec();
            if start + f >= n {
                row[features::ROOT_ANG_VEL] = 0.0;
                row[features::ROOT_LIN_VEL] = 0.0;
                row[features::ROOT_LIN_VEL + 1] = 0.0;
            }
            out.extend(row);
        }
        out
    }

    /// One window of `frames` frames: a single clip, or two joined with a crossfade.
    pub fn window(&self, frames: usize, rng: &mut Rng) -> Window {
        let a = self.clips[rng.below(self.clips.len())];
        let pair = frames >= 4 * FRAMES_PER_TOKEN && rng.uniform() < self.cfg.pair_prob;
        let split = if pair {
            // Switch on a token boundary somewhere in the middle half.
            let tokens = frames / FRAMES_PER_TOKEN;
            (tokens / 4 + rng.below(tokens / 2 + 1)) * FRAMES_PER_TOKEN
        } else {
            frames
        };
        let ea = &self.store.index.clips[a];
        let mut raw = self.take(a, frames, rng);
        let ca = self.random_caption(ea.content, rng);
        let mut content = vec![ea.content; frames];
        let mut style = vec![ea.style; frames];
        let mut caption = vec![ca; frames];
        let mut clip = vec![a; frames];
        if pair {
            let same = if rng.uniform() < self.cfg.same_content_prob {
                let styles = self.by_pair[ea.content].iter().enumerate();
                pick(styles.filter(|(s, _)| *s != ea.style).map(|(_, g)| g), rng)
            } else {
                None
            };
            let b = same.unwrap_or_else(|| self.clips[rng.below(self.clips.len())]);
            let eb = &self.store.index.clips[b];
            let rb = self.take(b, frames - split, rng);
            let cb = self.random_caption(eb.content, rng);
            let blend = self.cfg.blend_frames.min(split).min(frames - split);
            for f in split..frames {
                let k = f - split;
                let src = &rb[k * FEATURE_DIM..(k + 1) * FEATURE_DIM];
                let dst = &mut raw[f * FEATURE_DIM..(f + 1) * FEATURE_DIM];
                // Crossfade from clip a's continuation into clip b over `blend` frames.
                let w = if blend == 0 {
                    1.0
                } else {
                    ((k + 1) as f32 / (blend + 1) as f32).min(1.0)
                };
                for (d, s) in dst.iter_mut().zip(src) {
                    *d = *d * (1.0 - w) + *s * w;
                }
                content[f] = eb.content;
                style[f] = eb.style;
                caption[f] = cb;
                clip[f] = b;
            }
        }
        Window {
            x: self.normalize(&raw),
            frames,
            content,
            style,
            caption,
            clip,
        }
    }

    /// Normalized features of a training clip of `style` performing another content than `content`
    /// (`frames` rows, looped if short) and its index: the style reference SAM trains against, so the
    /// action must come from the text. `None` when the split holds no such clip.
    pub fn reference(
        &self,
        style: usize,
        content: usize,
        frames: usize,
        rng: &mut Rng,
    ) -> Option<(usize, Vec<f32>)> {
        let contents = self.by_pair.iter().enumerate();
        let clip = pick(
            contents
                .filter(|(c, _)| *c != content)
                .map(|(_, g)| &g[style]),
            rng,
        )?;
        let raw = self.take(clip, frames, rng);
        Some((clip, self.normalize(&raw)))
    }

    /// Normalized features of a training clip performing `content` in another style than `style`
    /// (`frames` rows) and its style: the style encoder's hard negative, one action in two manners.
    pub fn other_manner(
        &self,
        style: usize,
        content: usize,
        frames: usize,
        rng: &mut Rng,
    ) -> Option<(usize, Vec<f32>)> {
        let styles = self.by_pair.get(content)?.iter().enumerate();
        let clip = pick(styles.filter(|(s, _)| *s != style).map(|(_, g)| g), rng)?;
        let raw = self.take(clip, frames, rng);
        Some((self.store.index.clips[clip].style, self.normalize(&raw)))
    }

    fn normalize(&self, raw: &[f32]) -> Vec<f32> {
        let (mean, std) = (&self.store.mean, &self.store.std);
        raw.chunks(FEATURE_DIM)
            .flat_map(|r| r.iter().zip(mean).zip(std).map(|((v, m), s)| (v - m) / s))
            .collect()
    }

    /// A batch of windows of one shared length.
    pub fn batch(&self, size: usize, rng: &mut Rng) -> Vec<Window> {
        let frames = self.length(rng);
        (0..size).map(|_| self.window(frames, rng)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rng_is_deterministic_and_roughly_normal() {
        let (mut a, mut b) = (Rng(7), Rng(7));
        assert_eq!(a.next_u64(), b.next_u64());
        let v: Vec<f32> = (0..20000).map(|_| a.normal()).collect();
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / v.len() as f32;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
    }

    #[test]
    fn caption_table_covers_all_contents() {
        let t = caption_table();
        assert!(t.len() >= 5 * CONTENTS.len());
        assert_eq!(t[0].0, 0);
        assert_eq!(t.last().unwrap().0, CONTENTS.len() - 1);
    }
}
