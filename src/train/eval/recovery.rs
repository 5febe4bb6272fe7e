//! Recovery of made manners ([`crate::train::augment`]) the generator never trained on: each
//! held-out walk reference is transformed by a held-out-range manner of one family (posture, swing
//! amplitude, tempo); a walk is generated with the reference and with its transform (same seed). The
//! generated clip's descriptor change is regressed on the reference's, through the origin, over every
//! descriptor dimension (standardized by the references' spread), case and seed: slope 1 carries the
//! transform whole, 0 ignores it; R² says how much of the generated change the reference's explains.

use super::judges::fit_length;
use super::sections::{describe, manner_references, walk_content};
use super::{cell, Context};
use crate::model::text::TextEncoder;
use crate::motion::features::{self, Features};
use crate::train::augment::{Manner, Range};
use crate::train::batch::Rng;
use crate::train::manner_judge::spreads;
use anyhow::Context as _;
use std::fmt::Write as _;

/// References per family (the first held-out walks), so the section stays a few minutes.
const REFERENCES: usize = 6;

/// One family of made manners: the held-out range's draw with every other transform at identity.
#[derive(Clone, Copy, Debug)]
enum Family {
    Posture,
    Amplitude,
    Tempo,
}

impl Family {
    const ALL: [Family; 3] = [Family::Posture, Family::Amplitude, Family::Tempo];

    fn name(self) -> &'static str {
        match self {
            Family::Posture => "posture offsets (15–22° per part)",
            Family::Amplitude => "swing amplitude (×0.5–0.6 or ×1.6–1.8 per part)",
            Family::Tempo => "tempo (×0.7–0.8 or ×1.3–1.4)",
        }
    }

    fn draw(self, rng: &mut Rng) -> Manner {
        let full = Manner::sample(rng, Range::HeldOut);
        let id = Manner::default();
        match self {
            Family::Posture => Manner {
                posture: full.posture,
                ..id
            },
            Family::Amplitude => Manner {
                amplitude: full.amplitude,
                ..id
            },
            Family::Tempo => Manner {
                tempo: full.tempo,
                ..id
            },
        }
    }
}

/// Slope and R² of `gen ≈ slope · refd` through the origin, over every (case, dimension).
fn fit(pairs: &[(Vec<f32>, Vec<f32>)]) -> (f64, f64) {
    let (mut xy, mut xx) = (0.0f64, 0.0f64);
    let mut ys = Vec::new();
    for (x, y) in pairs {
        for (a, b) in x.iter().zip(y) {
            xy += f64::from(*a) * f64::from(*b);
            xx += f64::from(*a) * f64::from(*a);
            ys.push(f64::from(*b));
        }
    }
    let slope = if xx > 0.0 { xy / xx } else { 0.0 };
    let mean = ys.iter().sum::<f64>() / ys.len().max(1) as f64;
    let tot: f64 = ys.iter().map(|y| (y - mean).powi(2)).sum();
    let res: f64 = pairs
        .iter()
        .flat_map(|(x, y)| x.iter().zip(y))
        .map(|(a, b)| (f64::from(*b) - slope * f64::from(*a)).powi(2))
        .sum();
    (slope, if tot > 0.0 { 1.0 - res / tot } else { 0.0 })
}

pub(super) fn recovery(cx: &Context, text: &mut TextEncoder) -> anyhow::Result<String> {
    let (store, o) = (cx.store, cx.o);
    let mut md = String::from("## Recovery of made manners\n\n");
    let refs: Vec<usize> = manner_references(store)
        .into_iter()
        .map(|(r, _)| r)
        .take(REFERENCES)
        .collect();
    if refs.len() < 2 {
        let _ = writeln!(
            md,
            "Fewer than two held-out walk references: nothing to measure.\n"
        );
        return Ok(md);
    }
    let frames = 200;
    let clips = &store.index.clips;
    let originals: Vec<Features> = refs
        .iter()
        .map(|&r| fit_length(store, r, clips[r].frames))
        .collect();
    let base: Vec<Vec<f32>> = originals
        .iter()
        .map(describe)
        .collect::<anyhow::Result<_>>()?;
    let spread = spreads(&base);
    let standardized = |a: &[f32], b: &[f32]| -> Vec<f32> {
        a.iter()
            .zip(b)
            .zip(&spread)
            .map(|((x, y), s)| (x - y) / s)
            .collect()
    };
    let _ = writeln!(
        md,
        "{} held-out walk references, each transformed by a made manner of one family from the range no \
         training batch draws from; a {frames}-frame walk generated with the reference and with its \
         transform (seeds {:?}). Slope of the generated descriptor change on the reference's (1: carried \
         whole, 0: ignored) and R², over every standardized descriptor dimension, case and seed.\n\n\
         | family | slope | R² | slope per seed |\n|---|---|---|---|",
        refs.len(),
        o.seeds
    );
    let walk = |text: &mut TextEncoder, reference: &Features, seed: u64| {
        describe(&cx.styled_like(
            text,
            walk_content(),
            reference,
            frames,
            seed,
            super::Weights::ours(o),
        )?)
    };
    // The walks with the untransformed references, per seed: every family compares against them.
    let plain: Vec<Vec<Vec<f32>>> = o
        .seeds
        .iter()
        .map(|&seed| originals.iter().map(|f| walk(text, f, seed)).collect())
        .collect::<anyhow::Result<_>>()?;
    for family in Family::ALL {
        let mut rng = Rng(0x5eed ^ family as u64);
        let mut pairs = Vec::new();
        let mut per_seed: Vec<f64> = Vec::new();
        let made: Vec<(Features, Vec<f32>)> = originals
            .iter()
            .zip(&base)
            .map(|(f, b)| {
                let m = features::decode(f, crate::motion::FPS as f32, Default::default())
                    .context("decode")?;
                let aug = features::encode(&family.draw(&mut rng).apply(&m)).context("encode")?;
                let d = describe(&aug)?;
                Ok((aug, standardized(&d, b)))
            })
            .collect::<anyhow::Result<_>>()?;
        for (&seed, g0s) in o.seeds.iter().zip(&plain) {
            let mut seed_pairs = Vec::new();
            for ((aug, dref), g0) in made.iter().zip(g0s) {
                let g1 = walk(text, aug, seed)?;
                seed_pairs.push((dref.clone(), standardized(&g1, g0)));
            }
            per_seed.push(fit(&seed_pairs).0);
            pairs.extend(seed_pairs);
        }
        let (slope, r2) = fit(&pairs);
        let _ = writeln!(
            md,
            "| {} | {slope:.2} | {r2:.2} | {} |",
            family.name(),
            cell(&per_seed)
        );
    }
    md.push('\n');
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::fit;

    #[test]
    fn the_fit_reads_slope_and_r2() {
        let x = vec![1.0, -2.0, 0.5];
        let half: Vec<f32> = x.iter().map(|v| 0.5 * v).collect();
        let (s, r2) = fit(&[(x.clone(), half)]);
        assert!((s - 0.5).abs() < 1e-9 && (r2 - 1.0).abs() < 1e-9);
        let (s, _) = fit(&[(x, vec![0.0; 3])]);
        assert_eq!(s, 0.0);
    }
}
