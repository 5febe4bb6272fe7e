//! Crossfades where an interval with a blend-in starts: the weights over the tokens around its start,
//! applied to the text rows and to the style codes.

use super::*;

/// Across a boundary into an interval with `blend_in` L starting at `start`, the weight of that
/// interval at token `k`: rising linearly over `[start − L/2, start + L/2)`, `None` outside it.
pub(super) fn blend_weight(k: usize, frames: usize, start: i64, len: i64) -> Option<f32> {
    if len <= 0 {
        return None;
    }
    let f = sample_frame(k, frames) as f32 + 0.5;
    let w = (f - (start as f32 - len as f32 / 2.0)) / len as f32;
    (w > 0.0 && w < 1.0).then_some(w)
}

/// The tokens a blend of `len` frames around `start` can touch.
pub(super) fn blend_tokens(start: i64, len: i64, tokens: usize) -> std::ops::Range<usize> {
    let a = (start - len / 2 - 1).max(0) as usize / FRAMES_PER_TOKEN;
    let b = ((start + len / 2 + 1).max(0) as usize).div_ceil(FRAMES_PER_TOKEN) + 1;
    a.min(tokens)..b.min(tokens)
}

/// Walks every blended boundary of one track: where the interval a token takes its value from
/// (`source`) changes between tokens `k − 1` and `k`, and the later one has a blend
/// (`blend_of` gives its start and length), `mix(t, k, w)` is called for each token `t` of either
/// interval inside the blend, `w` being the later interval's weight there.
pub(super) fn for_each_blend<S: Copy + PartialEq>(
    tokens: usize,
    frames: usize,
    source: impl Fn(usize) -> Option<S>,
    blend_of: impl Fn(S) -> (i64, i64),
    mut mix: impl FnMut(usize, usize, f32),
) {
    for k in 1..tokens {
        let (Some(a), Some(b)) = (source(k - 1), source(k)) else {
            continue;
        };
        let (start, len) = blend_of(b);
        if a == b || len <= 0 {
            continue;
        }
        for t in blend_tokens(start, len, tokens) {
            let s = source(t);
            if s != Some(a) && s != Some(b) {
                continue;
            }
            if let Some(w) = blend_weight(t, frames, start, len) {
                mix(t, k, w);
            }
        }
    }
}

/// Prompt cross-fades: each token in a blend takes the embeddings of the prompts on both sides of
/// the boundary mixed by [`blend_weight`], renormalized (the text encoder's embeddings are unit
/// vectors).
pub(super) fn blend_text(
    input: &ScoreInput,
    text_of: &[Option<usize>],
    rows: &mut [f32],
    frames: usize,
) {
    let hard = rows.to_vec();
    let row = |k: usize| &hard[k * TEXT_DIM..(k + 1) * TEXT_DIM];
    for_each_blend(
        text_of.len(),
        frames,
        |k| text_of[k],
        |j| (input.text[j].start, input.text[j].blend_in),
        |t, k, w| {
            let mixed: Vec<f32> = row(k - 1)
                .iter()
                .zip(row(k))
                .map(|(a, b)| a + w * (b - a))
                .collect();
            let norm = mixed.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
            for (o, m) in rows[t * TEXT_DIM..(t + 1) * TEXT_DIM]
                .iter_mut()
                .zip(&mixed)
            {
                *o = m / norm;
            }
        },
    );
}

/// Style cross-fades, slot by slot: where the interval a slot takes its style from changes and the
/// later one has a blend, the tokens around the boundary mix the two (strength-scaled) codes.
pub(super) fn blend_style(
    input: &ScoreInput,
    source: &[Option<StyleSource>],
    style: &mut [f32],
    frames: usize,
) {
    let hard = style.to_vec();
    let tokens = source.len() / NUM_STYLE_PARTS;
    let interval = |s: StyleSource| match s {
        StyleSource::Track(i) => &input.style[i],
        StyleSource::Lane(p, i) => &input.parts[p][i],
    };
    for slot in StyleSlot::ALL {
        let (si, r) = (slot.index(), slot_range(slot));
        let vals = |k: usize| &hard[k * STYLE_DIM + r.start..k * STYLE_DIM + r.end];
        for_each_blend(
            tokens,
            frames,
            |k| source[k * NUM_STYLE_PARTS + si],
            |b| (interval(b).start, interval(b).blend_in),
            |t, k, w| {
                let out = &mut style[t * STYLE_DIM + r.start..t * STYLE_DIM + r.end];
                for ((o, x), y) in out.iter_mut().zip(vals(k - 1)).zip(vals(k)) {
                    *o = x + w * (y - x);
                }
            },
        );
    }
}
