//! The sections after the tables: styles a variant never trained on, dataset 1's new actions, and the
//! retrieval of unseen walking manners.

use super::judges::{argmax, exported, fit_length, Judges};
use super::{cell, Context, Weights};
use crate::io::dataset::{Split, STYLES};
use crate::model::text::TextEncoder;
use crate::motion::features::{self, Features};
use crate::train::captions;
use crate::train::data_build::FeatureStore;
use crate::train::manner_judge::{descriptor, retrieval, Retrieval};
use anyhow::Context as _;
use std::fmt::Write as _;

impl Context<'_> {
    /// A `frames`-long generation of `content`'s first caption in the style of clip `reference`, as the
    /// app exports it.
    fn styled(
        &self,
        text: &mut TextEncoder,
        content: usize,
        reference: usize,
        frames: usize,
        seed: u64,
        w: Weights,
    ) -> anyhow::Result<Features> {
        let clip = &self.store.index.clips[reference];
        let reference = fit_length(self.store, reference, clip.frames);
        self.styled_like(text, content, &reference, frames, seed, w)
    }

    /// [`Self::styled`] with the reference given as raw features (a made manner, say).
    pub(super) fn styled_like(
        &self,
        text: &mut TextEncoder,
        content: usize,
        reference: &Features,
        frames: usize,
        seed: u64,
        w: Weights,
    ) -> anyhow::Result<Features> {
        let emb = text
            .encode(&[captions::canonical(content)])
            .map_err(|e| anyhow::anyhow!("{e}"))?[0];
        let code = self
            .model
            .encode_style(reference)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut cond = self.model.conditions(frames);
        cond.set_text(0..cond.tokens, &emb);
        cond.set_style(0..cond.tokens, &code);
        super::set_manner(self, &mut cond, 0..usize::MAX, reference, &emb)?;
        let (f, _, _) = exported(&(self.sample)(&cond, frames, seed, w)?, self.o.foot_lock)?;
        Ok(f)
    }
}

/// Content accuracy on dataset 1's actions that dataset 2 lacks (walk back or sideways, dash, bow, the
/// goodbyes, guide, and the normal-only call, respond, punch, kick, slash, dances): one generation per
/// action and seed from its first caption, with the style of a real clip of that action (a held-out one
/// where there is one), judged by a content classifier that knows dataset 1's contents.
pub(super) fn new_actions(
    cx: &Context,
    judges: &Judges,
    text: &mut TextEncoder,
) -> anyhow::Result<String> {
    use crate::io::dataset::{CONTENTS, DS2_CONTENTS};
    let (store, o) = (cx.store, cx.o);
    let mut md = String::from("## New actions (dataset 1)\n\n");
    if judges.content.classes <= DS2_CONTENTS {
        let _ = writeln!(
            md,
            "The content judge knows dataset 2's {} contents only: judge with classifiers trained on \
             both data sets (`--classifiers-all`).\n",
            judges.content.classes
        );
        return Ok(md);
    }
    let clips = &store.index.clips;
    let frames = 120;
    let mut rows: Vec<(usize, usize, f64, f64)> = Vec::new();
    for c in DS2_CONTENTS..CONTENTS.len().min(judges.content.classes) {
        let of = |split: Split| {
            (0..clips.len()).find(|&i| {
                clips[i].content == c
                    && !clips[i].mirrored
                    && clips[i].split == split
                    && clips[i].frames >= 32
            })
        };
        let Some(real) = of(Split::HeldOutPair)
            .or_else(|| of(Split::HeldOutTake))
            .or_else(|| of(Split::Train))
        else {
            continue;
        };
        let label = |f: &Features| -> anyhow::Result<usize> {
            Ok(argmax(&judges.probs(&judges.content, f)?))
        };
        let real_hit = (label(&fit_length(store, real, clips[real].frames))? == c) as u8 as f64;
        let mut hits = 0usize;
        for &seed in &o.seeds {
            let f = cx.styled(text, c, real, frames, seed, Weights::ours(o))?;
            hits += (label(&f)? == c) as usize;
        }
        rows.push((c, real, real_hit, hits as f64 / o.seeds.len().max(1) as f64));
    }
    let _ = writeln!(
        md,
        "One {frames}-frame generation per action and seed ({:?}) from its first caption, styled by a real \
         clip of the action; content judged by the {}-way classifier. Real: that clip itself.\n\n\
         | action | caption | style reference | Real | Ours |\n|---|---|---|---|---|",
        o.seeds, judges.content.classes
    );
    for (c, real, r, g) in &rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {r:.2} | {g:.2} |",
            CONTENTS[*c],
            captions::canonical(*c),
            clips[*real].name
        );
    }
    let n = rows.len().max(1) as f64;
    let _ = writeln!(
        md,
        "| **mean** | | | {:.2} | {:.2} |\n",
        rows.iter().map(|r| r.2).sum::<f64>() / n,
        rows.iter().map(|r| r.3).sum::<f64>() / n
    );
    Ok(md)
}

/// SRA on the styles a held-out-styles variant never trained on: each held-out take of those styles (up
/// to four per style) is the reference of a 200-frame generation of one of dataset 2's actions (another
/// than its own), judged by the style classifier, which knows every style.
pub(super) fn withheld(
    cx: &Context,
    judges: &Judges,
    text: &mut TextEncoder,
) -> anyhow::Result<String> {
    use crate::io::dataset::DS2_CONTENTS;
    let (store, o) = (cx.store, cx.o);
    let clips = &store.index.clips;
    let mut md = String::from("## Withheld styles\n\n");
    let mut cases: Vec<(usize, usize)> = Vec::new();
    for &s in &o.withheld_styles {
        let refs: Vec<usize> = (0..clips.len())
            .filter(|&i| {
                clips[i].style == s
                    && clips[i].split == Split::HeldOutTake
                    && !clips[i].mirrored
                    && clips[i].frames >= 60
            })
            .collect();
        let stride = (refs.len() / 4).max(1);
        for (k, &r) in refs.iter().step_by(stride).take(4).enumerate() {
            let content = (0..DS2_CONTENTS)
                .map(|c| (c + k * 3 + s) % DS2_CONTENTS)
                .find(|&c| c != clips[r].content)
                .unwrap_or(0);
            cases.push((r, content));
        }
    }
    if cases.is_empty() || o.withheld_styles.iter().any(|&s| s >= judges.style.classes) {
        let _ =
            writeln!(
            md,
            "No held-out takes of {:?}, or a style judge that does not know them ({} styles).\n",
            o.withheld_styles.iter().map(|&s| STYLES[s]).collect::<Vec<_>>(),
            judges.style.classes
        );
        return Ok(md);
    }
    let frames = 200;
    let mut per_seed: Vec<f64> = Vec::new();
    let mut per_style: Vec<(usize, usize)> = vec![(0, 0); STYLES.len()];
    for &seed in &o.seeds {
        let mut hits = 0usize;
        for &(r, content) in &cases {
            let f = cx.styled(text, content, r, frames, seed, Weights::ours(o))?;
            let hit = argmax(&judges.probs(&judges.style, &f)?) == clips[r].style;
            hits += hit as usize;
            let e = &mut per_style[clips[r].style];
            e.0 += hit as usize;
            e.1 += 1;
        }
        per_seed.push(hits as f64 / cases.len() as f64);
    }
    let _ = writeln!(
        md,
        "{} references (held-out takes of the withheld styles), each styling a {frames}-frame generation of \
         another action; style judged by the {}-way classifier. Compare the held-out-styles variant \
         (trained without these styles) with the full model on the same cases.\n\n| style | hits / \
         generations |\n|---|---|",
        cases.len(),
        judges.style.classes
    );
    for &s in &o.withheld_styles {
        let (h, n) = per_style[s];
        let _ = writeln!(md, "| {} | {h} / {n} |", STYLES[s]);
    }
    let _ = writeln!(md, "| **SRA top-1** | {} |\n", cell(&per_seed));
    Ok(md)
}

/// The manner-retrieval section (`train::manner_judge`): one walk generated per unseen reference, ranked
/// among all references by a descriptor of joint positions and speeds that no network computes.
pub(super) fn manner(cx: &Context, text: &mut TextEncoder) -> anyhow::Result<String> {
    let (store, o) = (cx.store, cx.o);
    let mut md = String::new();
    let refs = manner_references(store);
    let _ = writeln!(md, "## Manner retrieval\n");
    if refs.len() < 3 {
        let _ = writeln!(
            md,
            "Fewer than three held-out walk references in the data set ({}): nothing to rank.\n",
            refs.len()
        );
        return Ok(md);
    }
    let frames = 200;
    let walk = walk_content();
    let rows = manner_rows(cx, text, &refs, walk, frames)?;
    let clips = &store.index.clips;
    let names: Vec<String> = refs
        .iter()
        .map(|&(r, _)| format!("{} ({})", STYLES[clips[r].style], clips[r].dataset))
        .collect();
    let _ = writeln!(
        md,
        "{} walk references the generator never trained on, one per data set × style: {}. For each, a \
         {frames}-frame walk (\"{}\") in its style is generated and ranked among all references by the \
         distance of `train::manner_judge` descriptors (joint positions in the character's frame: means and \
         spreads; joint, travel and turning speeds; cadence), standardized by the references' spread. \
         Top-1: its own reference is the nearest (chance {:.2}); ratio: distance to its own reference over \
         the mean distance to the others (1 = the reference has no effect). Spread: mean pairwise distance \
         among the queries (references: {:.2}). Mean ± 95 % CI over seeds {:?}. The labels on the right \
         count top-1 hits over all seeds for references of dataset 2's seven manners and for dataset 1's.\n",
        refs.len(),
        names.join(", "),
        captions::canonical(walk),
        1.0 / refs.len() as f32,
        rows[0].1[0].spread_refs,
        o.seeds
    );
    manner_table(&mut md, &rows, &refs, store);
    Ok(md)
}

/// A row's name and its retrieval per seed (the Real row has one, seed-free), by the posture
/// descriptor and by the movement descriptor.
pub(super) type MannerRow = (String, Vec<Retrieval>, Vec<Retrieval>);

/// The Real row where every reference has another take, then the generated rows (Ours, No style).
fn manner_rows(
    cx: &Context,
    text: &mut TextEncoder,
    refs: &[(usize, Option<usize>)],
    walk: usize,
    frames: usize,
) -> anyhow::Result<Vec<MannerRow>> {
    let store = cx.store;
    let (ref_desc, ref_move) = describe_clips(store, refs.iter().map(|&(r, _)| r))?;
    let mut rows: Vec<MannerRow> = Vec::new();
    // Real: another take of each reference's style (only where every reference has one).
    if refs.iter().all(|(_, t)| t.is_some()) {
        let (q, qm) = describe_clips(store, refs.iter().map(|&(_, t)| t.expect("checked")))?;
        rows.push((
            "Real (another take of the reference's style)".into(),
            vec![retrieval(&q, &ref_desc)],
            vec![retrieval(&qm, &ref_move)],
        ));
    }
    let refs: Vec<usize> = refs.iter().map(|&(r, _)| r).collect();
    rows.extend(generated_rows(
        cx,
        text,
        &refs,
        walk,
        frames,
        (&ref_desc, &ref_move),
    )?);
    Ok(rows)
}

/// The generated rows of a retrieval (Ours, each path alone, No style): per seed, one `frames`-long
/// generation of `content` per reference in `refs`, ranked among `against` (the posture and the
/// movement descriptors of what each reference's generation should resemble, in `refs` order).
pub(super) fn generated_rows(
    cx: &Context,
    text: &mut TextEncoder,
    refs: &[usize],
    content: usize,
    frames: usize,
    against: (&[Vec<f32>], &[Vec<f32>]),
) -> anyhow::Result<Vec<MannerRow>> {
    let o = cx.o;
    let ours = Weights::ours(o);
    let mut generated = vec![("Ours".to_string(), ours)];
    if ours.manner != 0.0 {
        generated.push((
            format!("Manner term alone (w_s = 0, w_m = {})", ours.manner),
            Weights { style: 0.0, ..ours },
        ));
        generated.push((
            format!("Learned path alone (w_m = 0, w_s = {})", ours.style),
            Weights {
                manner: 0.0,
                ..ours
            },
        ));
    }
    generated.push(("No style (w_s = 0)".to_string(), Weights::NONE));
    let mut rows = Vec::new();
    for (name, ws) in generated {
        let (mut per_seed, mut per_seed_move) = (Vec::new(), Vec::new());
        for &seed in &o.seeds {
            let (mut q, mut qm) = (
                Vec::with_capacity(refs.len()),
                Vec::with_capacity(refs.len()),
            );
            for &r in refs {
                let (d, m) = describe_both(&cx.styled(text, content, r, frames, seed, ws)?)?;
                q.push(d);
                qm.push(m);
            }
            per_seed.push(retrieval(&q, against.0));
            per_seed_move.push(retrieval(&qm, against.1));
        }
        rows.push((name, per_seed, per_seed_move));
    }
    Ok(rows)
}

/// The manner descriptor of raw features, decoded as the app plays them.
pub(super) fn describe(f: &Features) -> anyhow::Result<Vec<f32>> {
    let m = features::decode(f, crate::motion::FPS as f32, Default::default()).context("decode")?;
    Ok(descriptor(&m))
}

/// Posture descriptors and movement descriptors, one of each per clip.
pub(super) type Descriptors = (Vec<Vec<f32>>, Vec<Vec<f32>>);

/// The posture and the movement descriptors of whole clips of the store, in order.
pub(super) fn describe_clips(
    store: &FeatureStore,
    clips: impl Iterator<Item = usize>,
) -> anyhow::Result<Descriptors> {
    let entries = &store.index.clips;
    Ok(clips
        .map(|c| describe_both(&fit_length(store, c, entries[c].frames)))
        .collect::<anyhow::Result<Vec<_>>>()?
        .into_iter()
        .unzip())
}

/// The posture and the movement descriptors of raw features, decoded as the app plays them.
pub(super) fn describe_both(f: &Features) -> anyhow::Result<(Vec<f32>, Vec<f32>)> {
    let m = features::decode(f, crate::motion::FPS as f32, Default::default()).context("decode")?;
    Ok((
        descriptor(&m),
        crate::train::manner_judge::movement_descriptor(&m),
    ))
}

fn manner_table(
    md: &mut String,
    rows: &[MannerRow],
    refs: &[(usize, Option<usize>)],
    store: &FeatureStore,
) {
    let clips = &store.index.clips;
    let _ = writeln!(
        md,
        "| row | top-1 | top-3 | own / other distance | spread | top-1, dataset-2 refs | top-1, dataset-1 refs |\n|---|---|---|---|---|---|---|"
    );
    for (name, rs, _) in rows {
        let col = |f: &dyn Fn(&Retrieval) -> f32| -> Vec<f64> {
            rs.iter().map(|r| f(r) as f64).collect()
        };
        let count = |dataset: u8| -> String {
            let (mut hit, mut all) = (0, 0);
            for r in rs {
                for (k, &(ri, _)) in refs.iter().enumerate() {
                    if clips[ri].dataset == dataset {
                        all += 1;
                        hit += r.hits[k] as usize;
                    }
                }
            }
            format!("{hit} / {all}")
        };
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} |",
            cell(&col(&|r| r.top1)),
            cell(&col(&|r| r.top3)),
            cell(&col(&|r| r.ratio)),
            cell(&col(&|r| r.spread_queries)),
            count(2),
            count(1)
        );
    }
    let _ = writeln!(md);
    let _ = writeln!(
        md,
        "The same walks ranked by the movement descriptor (`train::manner_judge::movement_descriptor`: \
         correlations of the body parts' speeds, the hips' bounce spectrum, correlations of the hands' and \
         feet's forward swings), which reads how the joints move together and which the manner term, \
         made of posture means and spreads, cannot satisfy by construction.\n"
    );
    let _ = writeln!(
        md,
        "| row | top-1 | top-3 | own / other distance |\n|---|---|---|---|"
    );
    for (name, _, rs) in rows {
        let col = |f: &dyn Fn(&Retrieval) -> f32| -> Vec<f64> {
            rs.iter().map(|r| f(r) as f64).collect()
        };
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} |",
            cell(&col(&|r| r.top1)),
            cell(&col(&|r| r.top3)),
            cell(&col(&|r| r.ratio)),
        );
    }
    let _ = writeln!(md);
}

pub(super) fn walk_content() -> usize {
    crate::io::dataset::CONTENTS
        .iter()
        .position(|c| *c == "walk")
        .expect("walk is a content")
}

/// Walk references the generator never trained on, one per (data set, style): a held-out take, or a
/// take of a held-out pair (dataset 2's walk × elderly). With each, another real walk of the same data
/// set and style for the Real row, when there is one.
pub(super) fn manner_references(store: &FeatureStore) -> Vec<(usize, Option<usize>)> {
    let clips = &store.index.clips;
    let walk = walk_content();
    let mut out: Vec<(usize, Option<usize>)> = Vec::new();
    for dataset in [2u8, 1] {
        for style in 0..STYLES.len() {
            let walks: Vec<usize> = (0..clips.len())
                .filter(|&i| {
                    let e = &clips[i];
                    e.dataset == dataset
                        && e.style == style
                        && e.content == walk
                        && !e.mirrored
                        && e.frames >= 60
                })
                .collect();
            let unseen = walks
                .iter()
                .copied()
                .find(|&i| clips[i].split == Split::HeldOutTake)
                .or_else(|| {
                    walks
                        .iter()
                        .copied()
                        .find(|&i| clips[i].split == Split::HeldOutPair)
                });
            if let Some(r) = unseen {
                let other = walks
                    .iter()
                    .copied()
                    .find(|&i| i != r && clips[i].split == Split::Train)
                    .or_else(|| walks.iter().copied().find(|&i| i != r));
                out.push((r, other));
            }
        }
    }
    out
}
