//! Training-free manner guidance: a second path from a reference to the generated motion, beside the
//! learned style code. After every denoising step the predicted clean motion's per-part posture
//! statistics (each joint rotation feature's mean over the reference's span, and its spread) are
//! pulled toward the reference's. The style code carries only what the style encoder learned to see;
//! these statistics carry any posture and any swing amplitude, so a manner the model never saw still
//! reaches the motion.
//!
//! The pull is taken in feature space and brought back to the latent as a difference of two
//! encodings, `x̂0 ← x̂0 + w (E(adjust(D(x̂0))) − E(D(x̂0)))`, so the VAE's reconstruction error cancels
//! (to first order) and `w = 0` is exactly the unguided sampler. No gradients: one decode and two
//! encodes of the small VAE per step. The decoder cannot reach every posture (a posture offset
//! through the shipped VAE's round trip keeps about a fifth of its descriptor change), so the decoded
//! result is projected once more in feature space ([`MannerTargets::project`]): in the loop the
//! term keeps the rest of the body and the contacts consistent with the new posture, the last
//! projection closes what the decoder leaves.
//!
//! The statistics of a reference carry its action along with its manner (a raised arm's mean pose is
//! the action's), so each body part takes the term only as far as the reference performs the
//! prompted action there ([`MannerGate`]: an action discriminant fitted on the training clips in made
//! manners); the model card's "The manner term" has the measurements, including three ways of
//! keeping another action out that did not pay.

use super::diffusion::X0Predictor;
use super::InferenceError;
use crate::model::config::STYLE_SLOTS;
use crate::model::style::StyleSlot;
use crate::model::vae::MotionVae;
use crate::motion::features::{FEATURE_DIM, ROTATIONS};
use candle_core::Tensor;

/// Ratio limits of the spread correction: a part that barely moves in the generated motion (or the
/// reference) is not blown up by a large ratio of two small numbers.
const SPREAD_RATIO: (f32, f32) = (0.5, 2.0);

/// Slots the manner term acts on: the root's path belongs to the prompt.
pub const MANNER_SLOTS: [StyleSlot; 5] = [
    StyleSlot::LeftLeg,
    StyleSlot::RightLeg,
    StyleSlot::Spine,
    StyleSlot::LeftArm,
    StyleSlot::RightArm,
];

/// The joint rotation columns (6D, six per joint) of a slot.
pub fn manner_columns(slot: StyleSlot) -> Vec<usize> {
    slot.joints()
        .iter()
        .flat_map(|&j| ROTATIONS + 6 * j..ROTATIONS + 6 * j + 6)
        .collect()
}

/// Per-slot posture statistics of one clip, in normalized feature units: for every column of
/// [`manner_columns`] its mean and standard deviation over the clip's frames.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MannerStats {
    /// Indexed by [`StyleSlot::index`]; the root slot is empty.
    pub mean: Vec<Vec<f32>>,
    pub std: Vec<Vec<f32>>,
}

impl MannerStats {
    /// The statistics of normalized features `x` (`frames × FEATURE_DIM`, row-major).
    pub fn of(x: &[f32], frames: usize) -> MannerStats {
        let rows: Vec<usize> = (0..frames).collect();
        let mut mean = vec![Vec::new(); STYLE_SLOTS];
        let mut std = vec![Vec::new(); STYLE_SLOTS];
        for s in MANNER_SLOTS {
            let (m, d) = column_stats(x, &rows, &manner_columns(s));
            mean[s.index()] = m;
            std[s.index()] = d;
        }
        MannerStats { mean, std }
    }

    pub fn is_finite(&self) -> bool {
        self.mean
            .iter()
            .chain(&self.std)
            .flatten()
            .all(|v| v.is_finite())
    }
}

/// File beside the weights holding the [`MannerGate`].
pub const GATE_FILE: &str = "manner_gate.json";

/// Which body parts of a reference may pass their posture to a motion of a given action. A
/// reference's statistics carry its action with its manner (a waving arm's mean pose is the wave),
/// and no distance on them tells a strong manner from another action (a 20° stoop moves the spine's
/// statistics further than any trained action does). So the gate asks what action the reference
/// performs: a linear discriminant over all parts' statistics, fitted on the training clips each
/// also put in made manners (`flexmogen data manner-gate`), so that it looks past posture offsets
/// and swing amplitude. A part then takes the term by the probability that the reference performs
/// the prompted action, or one whose mean posture on that part is the same (a turning walk's arms
/// for a walk). A prompt outside the model's actions, or no prompt, takes the reference whole,
/// since then the reference is all that says what to do.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MannerGate {
    /// The mean statistics of each trained action over its training clips, by action name.
    pub actions: Vec<(String, MannerStats)>,
    /// Per slot ([`StyleSlot::index`]): two actions whose means lie within this
    /// [`posture_distance`] on the slot hold it alike.
    pub same_below: Vec<f32>,
    /// Standardization of [`gate_features`]: `(x − center) · scale`.
    pub center: Vec<f32>,
    pub scale: Vec<f32>,
    /// Per action (in `actions` order), the discriminant's weights and bias: the action's score is
    /// `coef · x + bias`, its probability the softmax over actions.
    pub coef: Vec<Vec<f32>>,
    pub bias: Vec<f32>,
    /// How it was fitted and how well it names actions, in and out of made manners.
    pub calibration: Vec<String>,
}

/// RMS over a slot's columns of the difference of two clips' means and spreads.
pub fn posture_distance(a: &MannerStats, b: &MannerStats, slot: StyleSlot) -> f32 {
    let i = slot.index();
    let (n, sum) = a.mean[i]
        .iter()
        .zip(&b.mean[i])
        .chain(a.std[i].iter().zip(&b.std[i]))
        .fold((0usize, 0f32), |(n, s), (x, y)| {
            (n + 1, s + (x - y).powi(2))
        });
    (sum / n.max(1) as f32).sqrt()
}

/// What the gate's discriminant reads: every manner slot's means, then its spreads.
pub fn gate_features(s: &MannerStats) -> Vec<f32> {
    MANNER_SLOTS
        .iter()
        .flat_map(|p| s.mean[p.index()].iter().chain(&s.std[p.index()]))
        .copied()
        .collect()
}

impl MannerGate {
    /// Reads `dir/manner_gate.json`; `Ok(None)` where the model has none (the term then acts on
    /// every part).
    pub fn load(dir: &std::path::Path) -> Result<Option<MannerGate>, String> {
        let p = dir.join(GATE_FILE);
        let text = match std::fs::read_to_string(&p) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("{}: {e}", p.display())),
        };
        let g: MannerGate =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?;
        g.check().map_err(|e| format!("{}: {e}", p.display()))?;
        Ok(Some(g))
    }

    fn check(&self) -> Result<(), String> {
        let k = self.actions.len();
        let d = self.center.len();
        let shapes = self.same_below.len() == STYLE_SLOTS
            && self.scale.len() == d
            && self.coef.len() == k
            && self.bias.len() == k
            && self.coef.iter().all(|c| c.len() == d)
            && self
                .actions
                .iter()
                .all(|(_, s)| s.mean.len() == STYLE_SLOTS && gate_features(s).len() == d);
        if !shapes {
            return Err(format!("the gate's arrays do not fit its {k} actions"));
        }
        let finite = self
            .same_below
            .iter()
            .chain(&self.center)
            .chain(&self.scale)
            .chain(&self.bias)
            .chain(self.coef.iter().flatten())
            .all(|v| v.is_finite())
            && self.actions.iter().all(|(_, s)| s.is_finite());
        if !finite {
            return Err("the gate holds a value that is not a finite number".into());
        }
        Ok(())
    }

    pub fn save(&self, dir: &std::path::Path) -> Result<(), String> {
        let text = serde_json::to_string(self).expect("a gate serializes");
        crate::io::write_atomic(&dir.join(GATE_FILE), text.as_bytes()).map_err(|e| e.to_string())
    }

    /// The probability of each action (in `actions` order) that a clip with statistics `s`
    /// performs it.
    pub fn action_probabilities(&self, s: &MannerStats) -> Vec<f32> {
        let x: Vec<f32> = gate_features(s)
            .iter()
            .zip(&self.center)
            .zip(&self.scale)
            .map(|((v, c), k)| (v - c) * k)
            .collect();
        let scores: Vec<f32> = self
            .coef
            .iter()
            .zip(&self.bias)
            .map(|(w, b)| w.iter().zip(&x).map(|(a, b)| a * b).sum::<f32>() + b)
            .collect();
        let top = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = scores.iter().map(|v| (v - top).exp()).collect();
        let z: f32 = e.iter().sum();
        e.iter().map(|v| v / z).collect()
    }

    /// The share of the term each slot of `reference` takes under a prompt of `action` (`None`:
    /// outside the model's actions or no prompt, every slot whole).
    pub fn weights(&self, action: Option<&str>, reference: &MannerStats) -> [f32; STYLE_SLOTS] {
        let mut w = [1.0; STYLE_SLOTS];
        let Some(a) = action.and_then(|a| self.actions.iter().position(|(n, _)| n == a)) else {
            return w;
        };
        let p = self.action_probabilities(reference);
        for s in MANNER_SLOTS {
            let i = s.index();
            w[i] = (0..self.actions.len())
                .filter(|&b| {
                    b == a
                        || posture_distance(&self.actions[a].1, &self.actions[b].1, s)
                            <= self.same_below[i]
                })
                .map(|b| p[b])
                .sum::<f32>()
                .clamp(0.0, 1.0);
        }
        w
    }
}

fn column_stats(x: &[f32], rows: &[usize], cols: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let n = rows.len().max(1) as f32;
    let mean: Vec<f32> = cols
        .iter()
        .map(|&c| rows.iter().map(|&r| x[r * FEATURE_DIM + c]).sum::<f32>() / n)
        .collect();
    let std = cols
        .iter()
        .zip(&mean)
        .map(|(&c, &m)| {
            let v = rows
                .iter()
                .map(|&r| (x[r * FEATURE_DIM + c] - m).powi(2))
                .sum::<f32>()
                / n;
            v.sqrt()
        })
        .collect();
    (mean, std)
}

/// Per-token manner targets of one sequence: `at[k · STYLE_SLOTS + slot]` indexes `targets` (the
/// reference in force on that slot at token `k`), `None` where no reference is; `gate` (same
/// layout) is the share of the term that slot takes there ([`MannerGate`]).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct MannerTargets {
    pub targets: Vec<MannerStats>,
    pub at: Vec<Option<usize>>,
    pub gate: Vec<f32>,
}

impl MannerTargets {
    pub fn new(tokens: usize) -> Self {
        MannerTargets {
            targets: Vec::new(),
            at: vec![None; tokens * STYLE_SLOTS],
            gate: vec![1.0; tokens * STYLE_SLOTS],
        }
    }

    /// [`Self::set`] on one slot with the share `weight` of the term (0 leaves the slot free).
    pub fn set_gated(
        &mut self,
        tokens: std::ops::Range<usize>,
        slot: StyleSlot,
        stats: &MannerStats,
        weight: f32,
    ) {
        let w = if weight.is_finite() {
            weight.clamp(0.0, 1.0)
        } else {
            0.0
        };
        if w == 0.0 {
            for k in tokens.start..tokens.end.min(self.tokens()) {
                self.at[k * STYLE_SLOTS + slot.index()] = None;
            }
            return;
        }
        self.set(tokens.clone(), &[slot], stats);
        for k in tokens.start..tokens.end.min(self.tokens()) {
            self.gate[k * STYLE_SLOTS + slot.index()] = w;
        }
    }

    pub fn tokens(&self) -> usize {
        self.at.len() / STYLE_SLOTS
    }

    /// Sets `stats` as the target of `slots` over `tokens` (clipped to the sequence).
    pub fn set(
        &mut self,
        tokens: std::ops::Range<usize>,
        slots: &[StyleSlot],
        stats: &MannerStats,
    ) {
        let i = match self.targets.iter().position(|t| t == stats) {
            Some(i) => i,
            None => {
                self.targets.push(stats.clone());
                self.targets.len() - 1
            }
        };
        for k in tokens.start..tokens.end.min(self.tokens()) {
            for s in slots {
                self.at[k * STYLE_SLOTS + s.index()] = Some(i);
                self.gate[k * STYLE_SLOTS + s.index()] = 1.0;
            }
        }
    }

    /// Frees the tokens marked `true` in `keep` (those a regeneration keeps): the term must not
    /// touch frames the user kept.
    pub fn release(&mut self, keep: &[bool]) {
        for (k, &kept) in keep.iter().enumerate().take(self.tokens()) {
            if kept {
                self.at[k * STYLE_SLOTS..(k + 1) * STYLE_SLOTS].fill(None);
            }
        }
    }

    pub fn is_empty(&self) -> bool {
        self.at.iter().all(Option::is_none)
    }

    /// [`Self::adjust`] blended: `y + weight (adjust(y) − y)`, `weight` clamped to `0..=1`.
    pub fn project(&self, y: &mut [f32], frames: usize, frames_per_token: usize, weight: f32) {
        let w = weight.clamp(0.0, 1.0);
        if w == 0.0 || self.is_empty() {
            return;
        }
        let before = y.to_vec();
        self.adjust(y, frames, frames_per_token);
        for (v, b) in y.iter_mut().zip(before) {
            *v = b + w * (*v - b);
        }
    }

    /// Normalized features `y` (`frames × FEATURE_DIM`, `frames_per_token` frames a token) moved
    /// toward the targets: on each slot and each span sharing one target, every rotation column is
    /// re-centred on the target mean and its spread scaled toward the target's (by the share
    /// `gate` of each token's slot).
    pub fn adjust(&self, y: &mut [f32], frames: usize, frames_per_token: usize) {
        let last = self.tokens().saturating_sub(1);
        let token = |f: usize| (f / frames_per_token).min(last);
        let rows_of = |i: usize, s: StyleSlot| -> Vec<usize> {
            (0..frames)
                .filter(|&f| {
                    let k = (f / frames_per_token).min(last);
                    self.at[k * STYLE_SLOTS + s.index()] == Some(i)
                })
                .collect()
        };
        for (i, target) in self.targets.iter().enumerate() {
            for s in MANNER_SLOTS {
                let rows = rows_of(i, s);
                if rows.len() < 2 {
                    continue;
                }
                let cols = manner_columns(s);
                let (m, d) = column_stats(y, &rows, &cols);
                let (tm, td) = (&target.mean[s.index()], &target.std[s.index()]);
                for (ci, &c) in cols.iter().enumerate() {
                    let ratio = if d[ci] > 1e-4 {
                        (td[ci].max(0.0) / d[ci]).clamp(SPREAD_RATIO.0, SPREAD_RATIO.1)
                    } else {
                        1.0
                    };
                    for &r in &rows {
                        let g = self.gate[token(r) * STYLE_SLOTS + s.index()];
                        let v = &mut y[r * FEATURE_DIM + c];
                        *v += g * ((*v - m[ci]) * ratio + tm[ci] - *v);
                    }
                }
            }
        }
    }
}

/// An [`X0Predictor`] with the manner term applied to the inner predictor's x̂0 at weight `weight`.
pub struct MannerGuided<'a> {
    pub inner: &'a dyn X0Predictor,
    pub vae: &'a MotionVae,
    pub targets: &'a MannerTargets,
    pub weight: f32,
    pub frames_per_token: usize,
}

impl X0Predictor for MannerGuided<'_> {
    fn predict_x0(&self, z_t: &Tensor, t: usize) -> Result<Tensor, InferenceError> {
        let x0 = self.inner.predict_x0(z_t, t)?;
        if self.weight == 0.0 || self.targets.is_empty() {
            return Ok(x0);
        }
        let y = self.vae.decode_chunked(&x0, 512)?;
        let (_, frames, _) = y.dims3()?;
        let mut adjusted = y.flatten_all()?.to_vec1::<f32>()?;
        self.targets
            .adjust(&mut adjusted, frames, self.frames_per_token);
        let y2 = Tensor::from_vec(adjusted, y.shape(), y.device())?;
        let (e1, _) = self.vae.encode(&y)?;
        let (e2, _) = self.vae.encode(&y2)?;
        Ok((x0 + ((e2 - e1)? * self.weight as f64)?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(frames: usize, offset: f32, scale: f32) -> Vec<f32> {
        (0..frames * FEATURE_DIM)
            .map(|i| offset + scale * ((i / FEATURE_DIM) as f32 * 0.3 + (i % 7) as f32).sin())
            .collect()
    }

    #[test]
    fn adjusting_toward_a_clips_statistics_reaches_them() {
        let reference = MannerStats::of(&clip(40, 0.5, 2.0), 40);
        let mut t = MannerTargets::new(10);
        t.set(2..10, &MANNER_SLOTS, &reference);
        let mut y = clip(40, 0.0, 1.0);
        let before = y.clone();
        t.adjust(&mut y, 40, 4);
        // Tokens 0–1 have no target and stay; the rest take the reference's mean and spread.
        assert_eq!(y[..8 * FEATURE_DIM], before[..8 * FEATURE_DIM]);
        let got = MannerStats::of(&y[8 * FEATURE_DIM..], 32);
        for s in MANNER_SLOTS {
            for (a, b) in got.mean[s.index()].iter().zip(&reference.mean[s.index()]) {
                assert!((a - b).abs() < 1e-4, "{s:?} mean {a} vs {b}");
            }
            for (a, b) in got.std[s.index()].iter().zip(&reference.std[s.index()]) {
                assert!((a - b).abs() < 0.05 * b.max(0.1), "{s:?} spread {a} vs {b}");
            }
        }
        // Columns outside the slots' rotations (root velocities, contacts) are untouched.
        for r in 0..40 {
            for c in (0..ROTATIONS).chain(crate::motion::features::CONTACTS..FEATURE_DIM) {
                assert_eq!(y[r * FEATURE_DIM + c], before[r * FEATURE_DIM + c]);
            }
        }
    }

    #[test]
    fn a_gated_slot_moves_by_its_share_and_a_shut_one_not_at_all() {
        let reference = MannerStats::of(&clip(40, 0.5, 2.0), 40);
        let mut t = MannerTargets::new(10);
        t.set_gated(0..10, StyleSlot::Spine, &reference, 0.5);
        t.set_gated(0..10, StyleSlot::LeftArm, &reference, 0.0);
        let mut y = clip(40, 0.0, 1.0);
        let before = y.clone();
        t.adjust(&mut y, 40, 4);
        let (got, was) = (MannerStats::of(&y, 40), MannerStats::of(&before, 40));
        let i = StyleSlot::Spine.index();
        for ((g, w), r) in got.mean[i].iter().zip(&was.mean[i]).zip(&reference.mean[i]) {
            assert!(
                (g - 0.5 * (w + r)).abs() < 1e-4,
                "spine mean {g}, halfway {}",
                0.5 * (w + r)
            );
        }
        assert_eq!(t.at[StyleSlot::LeftArm.index()], None);
        for c in manner_columns(StyleSlot::LeftArm) {
            assert_eq!(y[c], before[c]);
        }
    }

    #[test]
    fn one_target_is_stored_once() {
        let s = MannerStats::of(&clip(8, 0.0, 1.0), 8);
        let mut t = MannerTargets::new(4);
        t.set(0..2, &MANNER_SLOTS, &s);
        t.set(2..4, &[StyleSlot::Spine], &s);
        assert_eq!(t.targets.len(), 1);
        assert_eq!(t.at[2 * STYLE_SLOTS + StyleSlot::Spine.index()], Some(0));
        assert_eq!(t.at[2 * STYLE_SLOTS + StyleSlot::LeftArm.index()], None);
    }
}
