//! `flexmogen eval`: DESIGN.md's protocol on the held-out takes and the held-out pairs, with a Real row
//! and the baselines (no style: w_s = 0; one global style vector for the whole sequence; a copy of the
//! reference clip), single style at several lengths and two styles switching at the mid-point. Every
//! number is a mean over seeds with its 95 % confidence interval.

use super::captions;
use super::classifier::{self, Classifier, Target};
use super::data_build::FeatureStore;
use super::metrics::{
    foot_skating_ratio, frechet_distance, mean_ci95, switch_measures, top_k_accuracy,
};
use crate::inference::{Model, SampleOptions};
use crate::io::dataset::{Split, HELD_OUT_PAIRS, STYLES};
use crate::model::text::TextEncoder;
use crate::motion::features::{self, Features, FEATURE_DIM};
use crate::motion::foot_lock;
use anyhow::Context;
use candle_core::{Device, Tensor, D};
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(Clone, Debug)]
pub struct EvalOptions {
    pub model: PathBuf,
    pub data: PathBuf,
    pub classifiers: PathBuf,
    /// Judges that know both data sets' labels (`train classifiers` on a build of both), if any: the
    /// single-style tables add their SRA and content accuracy, and the new actions are judged by them.
    pub classifiers_all: Option<PathBuf>,
    pub out: PathBuf,
    /// Test cases per split.
    pub cases: usize,
    pub seeds: Vec<u64>,
    /// DDIM steps per generation (fewer than the app's 100 to keep the evaluation affordable).
    pub steps: usize,
    pub single_lengths: Vec<usize>,
    pub switch_lengths: Vec<usize>,
    /// Guidance of the "Ours" rows (the No-style row uses w_s = 0).
    pub guidance: crate::inference::diffusion::Guidance,
    /// Clean up foot contacts of generated motion as the app does before judging it (`motion::foot_lock`).
    pub foot_lock: bool,
    /// Where to write one CSV line per two-style sequence (its measures and the per-window margin
    /// p_B − p_A), to see what drives a mean; None: not written.
    pub details: Option<PathBuf>,
    /// The splits to judge: the two held-out ones for the report; `Train` alone to choose sampler
    /// settings without looking at the held-out clips.
    pub splits: Vec<Split>,
    /// Which sections to write.
    pub sections: Sections,
    /// Styles withheld from a held-out-styles variant (`data build --withhold-styles`): the report adds
    /// SRA on references of these styles, for that variant and the full model alike.
    pub withheld_styles: Vec<usize>,
}

/// The parts of the report: everything, the decoder alone (the single-style tables' Real and
/// Real-through-the-VAE rows), or the manners the generator never saw alone (withheld styles, retrieval).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Sections {
    #[default]
    All,
    Vae,
    Unseen,
}

struct Judges {
    style: Classifier,
    content: Classifier,
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl Judges {
    fn tensor(&self, f: &Features) -> anyhow::Result<Tensor> {
        let x: Vec<f32> = f
            .data
            .chunks(FEATURE_DIM)
            .flat_map(|r| {
                r.iter()
                    .zip(&self.mean)
                    .zip(&self.std)
                    .map(|((v, m), s)| (v - m) / s)
            })
            .collect();
        Ok(Tensor::from_vec(
            x,
            (1, f.frames, FEATURE_DIM),
            &Device::Cpu,
        )?)
    }

    fn probs(&self, clf: &Classifier, f: &Features) -> anyhow::Result<Vec<f32>> {
        let logits = clf.forward(&self.tensor(f)?)?;
        Ok(candle_nn::ops::softmax(&logits, D::Minus1)?
            .flatten_all()?
            .to_vec1()?)
    }

    fn embed(&self, f: &Features) -> anyhow::Result<Vec<f32>> {
        let a = self
            .style
            .embed(&self.tensor(f)?)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let b = self
            .content
            .embed(&self.tensor(f)?)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(a.into_iter().chain(b).collect())
    }
}

/// A clip's raw features, looped (by repeating the clip) or cut to `frames`.
fn fit_length(store: &FeatureStore, clip: usize, frames: usize) -> Features {
    let rows = store.clip(clip);
    let n = rows.len() / FEATURE_DIM;
    let data = (0..frames)
        .flat_map(|f| {
            rows[(f % n) * FEATURE_DIM..(f % n + 1) * FEATURE_DIM]
                .iter()
                .copied()
        })
        .collect();
    Features { data, frames }
}

#[derive(Clone, Debug)]
struct Case {
    content: usize,
    style: usize,
    /// A real clip of (content, style): the Real row.
    real: usize,
    /// A clip of the same style performing another content: the style reference.
    reference: usize,
    /// For two-style sequences: a reference of another style.
    second: usize,
}

fn cases(store: &FeatureStore, split: Split, count: usize) -> Vec<Case> {
    let clips = &store.index.clips;
    // References come from held-out takes, or from training clips when tuning on the training split.
    let ref_split = if split == Split::Train {
        Split::Train
    } else {
        Split::HeldOutTake
    };
    // Dataset 2's clips only: the table stays comparable across models and judges of its 7 styles.
    let ds2 = |i: usize| clips[i].dataset == 2;
    let takes: Vec<usize> = (0..clips.len())
        .filter(|&i| clips[i].split == ref_split && !clips[i].mirrored && ds2(i))
        .collect();
    let pool: Vec<usize> = (0..clips.len())
        .filter(|&i| {
            clips[i].split == split && !clips[i].mirrored && clips[i].frames >= 60 && ds2(i)
        })
        .collect();
    let mut out = Vec::new();
    let mut k = 0usize;
    while out.len() < count && k < pool.len() * 4 {
        // Spread the cases over the split's pairs by striding through the sorted pool.
        let real = pool[(k * 7919) % pool.len()];
        k += 1;
        let (c, s) = (clips[real].content, clips[real].style);
        if split == Split::HeldOutPair
            && !HELD_OUT_PAIRS.contains(&(crate::io::dataset::CONTENTS[c], STYLES[s]))
        {
            continue;
        }
        // Rotate through the style's other contents, so no single action stands for the style.
        let refs: Vec<usize> = takes
            .iter()
            .copied()
            .filter(|&i| clips[i].style == s && clips[i].content != c && clips[i].frames >= 60)
            .collect();
        let reference = (!refs.is_empty()).then(|| refs[(k * 31) % refs.len()]);
        let second = takes
            .iter()
            .copied()
            .find(|&i| {
                clips[i].style != s
                    && clips[i].content != c
                    && clips[i].frames >= 60
                    && (clips[i].style + k).is_multiple_of(3)
            })
            .or_else(|| {
                takes
                    .iter()
                    .copied()
                    .find(|&i| clips[i].style != s && clips[i].frames >= 60)
            });
        if let (Some(reference), Some(second)) = (reference, second) {
            if out.iter().any(|o: &Case| o.real == real) {
                continue;
            }
            out.push(Case {
                content: c,
                style: s,
                real,
                reference,
                second,
            });
        }
    }
    out
}

/// Linear probes on the style encoder's mean codes (DESIGN.md): fitted on training clips, scored on the
/// held-out takes. Style should be near perfect; content near chance (0.10) when the code is free of the
/// action. Measured on the raw codes, on the codes as SAM sees them (the model's eraser applied), and,
/// for a model without one, on codes erased by an eraser fitted here.
pub struct Probes {
    /// (style, content) accuracy per code variant, with its name.
    pub rows: Vec<(&'static str, f32, f32)>,
    pub train_clips: usize,
    pub test_clips: usize,
}

pub fn code_probes(model: &Model, store: &FeatureStore) -> anyhow::Result<Probes> {
    let clips = &store.index.clips;
    let pick = |split: Split, stride: usize| -> Vec<usize> {
        (0..clips.len())
            .filter(|&i| clips[i].split == split && clips[i].frames >= 32 && clips[i].dataset == 2)
            .step_by(stride)
            .collect()
    };
    let (train, test) = (pick(Split::Train, 4), pick(Split::HeldOutTake, 1));
    let codes = |ids: &[usize]| -> anyhow::Result<Vec<Vec<f32>>> {
        ids.iter()
            .map(|&i| {
                model
                    .raw_style_code(&fit_length(store, i, clips[i].frames))
                    .map_err(|e| anyhow::anyhow!("{e}"))
            })
            .collect()
    };
    let labels = |ids: &[usize], content: bool| -> Vec<usize> {
        ids.iter()
            .map(|&i| {
                if content {
                    clips[i].content
                } else {
                    clips[i].style
                }
            })
            .collect()
    };
    let probe = |xa: &[Vec<f32>], xb: &[Vec<f32>], content: bool| -> anyhow::Result<f32> {
        let u = |v: Vec<usize>| v.into_iter().map(|x| x as u32).collect::<Vec<_>>();
        let classes = if content {
            crate::io::dataset::CONTENTS.len()
        } else {
            STYLES.len()
        };
        Ok(super::metrics::linear_probe(
            xa,
            &u(labels(&train, content)),
            xb,
            &u(labels(&test, content)),
            classes,
        )?)
    };
    let (xa, xb) = (codes(&train)?, codes(&test)?);
    let enc = &model.nets.style_encoder;
    let (slots, w) = (enc.eraser_center.dim(0)?, enc.eraser_center.dim(1)?);
    let model_eraser = super::erase::Eraser {
        proj: enc.eraser_proj.flatten_all()?.to_vec1()?,
        center: enc.eraser_center.flatten_all()?.to_vec1()?,
    };
    let mut variants: Vec<(&'static str, super::erase::Eraser)> = Vec::new();
    if enc.has_eraser()? {
        variants.push(("erased by the model's eraser (what SAM sees)", model_eraser));
    } else {
        let e = super::erase::fit(
            &xa,
            &labels(&train, true),
            crate::io::dataset::CONTENTS.len(),
            slots,
            w,
        );
        variants.push(("erased by an eraser fitted here (the model has none)", e));
    }
    let mut rows = vec![(
        "raw mean codes",
        probe(&xa, &xb, false)?,
        probe(&xa, &xb, true)?,
    )];
    for (name, e) in variants {
        let ea: Vec<Vec<f32>> = xa.iter().map(|x| e.apply(x, slots, w)).collect();
        let eb: Vec<Vec<f32>> = xb.iter().map(|x| e.apply(x, slots, w)).collect();
        rows.push((name, probe(&ea, &eb, false)?, probe(&ea, &eb, true)?));
    }
    Ok(Probes {
        rows,
        train_clips: train.len(),
        test_clips: test.len(),
    })
}

/// Per row of one seed: style probabilities, their labels, content probabilities, embeddings, skating.
#[derive(Default)]
struct SeedRow {
    style: Vec<Vec<f32>>,
    labels: Vec<usize>,
    content: Vec<Vec<f32>>,
    style_all: Vec<Vec<f32>>,
    content_all: Vec<Vec<f32>>,
    embed: Vec<Vec<f32>>,
    skate: Vec<f64>,
    raw_skate: Vec<f64>,
}

#[derive(Default)]
struct Row {
    sra1_all: Vec<f64>,
    content_all: Vec<f64>,
    sra1: Vec<f64>,
    sra2: Vec<f64>,
    sra3: Vec<f64>,
    content: Vec<f64>,
    fid: Vec<f64>,
    skate: Vec<f64>,
    raw_skate: Vec<f64>,
}

/// The motion a generation exports (foot contacts cleaned up when `lock`), as features for the judges,
/// with its skating ratio before and after the cleanup.
fn exported(f: &Features, lock: bool) -> anyhow::Result<(Features, f32, f32)> {
    let mut motion =
        features::decode(f, crate::motion::FPS as f32, Default::default()).context("decode")?;
    let raw = foot_skating_ratio(&motion);
    if !lock {
        return Ok((f.clone(), raw, raw));
    }
    let before = motion.clone();
    let report = foot_lock::clean_up(&mut motion, f);
    // Only what the cleanup changed is added to the model's features: re-encoding everything would also
    // re-orthonormalize the model's 6D rotations, which moves low-variance channels by many standard
    // deviations and says nothing about the motion.
    let mut locked = f.clone();
    // The root's corrected steps, in each frame's own heading (as decode integrates them).
    let mut yaw = 0f32;
    for k in 0..f.frames.saturating_sub(1) {
        let step = report.root_offset[k + 1] - report.root_offset[k];
        let local = glam::Quat::from_rotation_y(yaw).inverse() * step;
        let row = locked.row_mut(k);
        row[features::ROOT_LIN_VEL] += local.x;
        row[features::ROOT_LIN_VEL + 1] += local.z;
        yaw += f.row(k)[features::ROOT_ANG_VEL];
    }
    for k in 0..f.frames {
        for j in 0..motion.num_joints() {
            let (q0, q1) = (before.rotations(k)[j], motion.rotations(k)[j]);
            if q0.dot(q1).abs() < 1.0 - 1e-7 {
                // The cleanup's change on top of the model's own (not quite orthonormal) 6D values.
                let at = features::ROTATIONS + 6 * j;
                let (d0, d1) = (features::rot_to_6d(q0), features::rot_to_6d(q1));
                for (i, v) in locked.row_mut(k)[at..at + 6].iter_mut().enumerate() {
                    *v += d1[i] - d0[i];
                }
            }
        }
    }
    Ok((locked, raw, foot_skating_ratio(&motion)))
}

fn cell(v: &[f64]) -> String {
    let (m, h) = mean_ci95(v);
    if h.is_nan() {
        format!("{m:.3}")
    } else {
        format!("{m:.3} ± {h:.3}")
    }
}

pub fn run(o: &EvalOptions) -> anyhow::Result<String> {
    let store = FeatureStore::open(&o.data)?;
    let model = Model::load(&o.model).map_err(|e| anyhow::anyhow!("{e}"))?;
    let judges = Judges {
        style: classifier::load(&o.classifiers, Target::Style)?,
        content: classifier::load(&o.classifiers, Target::Content)?,
        mean: store.mean.clone(),
        std: store.std.clone(),
    };
    let judges_all = match &o.classifiers_all {
        Some(p) => Some(Judges {
            style: classifier::load(p, Target::Style)?,
            content: classifier::load(p, Target::Content)?,
            mean: store.mean.clone(),
            std: store.std.clone(),
        }),
        None => None,
    };
    let mut text =
        TextEncoder::load(TextEncoder::default_dir()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut md = String::new();
    let _ = writeln!(md, "# Evaluation\n");
    let _ = writeln!(
        md,
        "Model `{}`; {} cases per split, seeds {:?}, {} DDIM steps, w_c = {}, w_s = {} ({}). Mean ± 95 % CI over \
         seeds. Generated by `flexmogen eval` (DESIGN.md protocol; see `src/train/eval.rs`).\n",
        o.model.display(),
        o.cases,
        o.seeds,
        o.steps,
        o.guidance.w_content,
        o.guidance.w_style,
        if o.guidance.style_given_text {
            "style term G(c,s) − G(c,∅)"
        } else {
            "the paper's style term G(∅,s) − G(∅,∅)"
        }
    );
    if model.is_random_init() {
        let _ = writeln!(md, "**The model's weights are random-initialized.**\n");
    }
    let sample = |cond: &crate::inference::Conditions,
                  frames: usize,
                  seed: u64,
                  ws: f32|
     -> anyhow::Result<Features> {
        let mut opts = SampleOptions::default();
        opts.ddim.steps = o.steps;
        opts.ddim.seed = seed;
        opts.guidance = o.guidance;
        opts.guidance.w_style = ws;
        model
            .generate(cond, frames, &opts, &mut |_| {}, &|| false)
            .map_err(|e| anyhow::anyhow!("{e}"))
    };
    let cx = SectionContext {
        store: &store,
        model: &model,
        o,
        sample: &sample,
    };
    if o.sections == Sections::Unseen {
        if !o.withheld_styles.is_empty() {
            let wide = judges_all.as_ref().unwrap_or(&judges);
            md.push_str(&withheld_section(&cx, wide, &mut text)?);
        }
        md.push_str(&manner_section(&cx, &mut text)?);
        crate::io::write_atomic(&o.out, md.as_bytes())?;
        return Ok(md);
    }
    let probes = code_probes(&model, &store)?;
    if o.sections == Sections::Vae {
    } else if probes.test_clips == 0 {
        let _ = writeln!(
            md,
            "## Style-code probes\n\nNo held-out takes in the data set to score them on.\n"
        );
    } else {
        let _ = writeln!(
            md,
            "## Style-code probes\n\nLinear classifiers on the style encoder's mean codes, fitted on {} \
             training clips, scored on {} held-out takes. Style should be near 1, content near chance \
             (0.10) when the code carries no action.\n\n| codes | style probe | content probe |\n|---|---|---|",
            probes.train_clips, probes.test_clips
        );
        for (name, st, ct) in &probes.rows {
            let _ = writeln!(md, "| {name} | {st:.3} | {ct:.3} |");
        }
        let _ = writeln!(md);
    }
    let mut details =
        String::from("split,frames,seed,case,style_a,style_b,row,sra_a,sra_b,leak,delay,margins\n");
    for &split in &o.splits {
        let cs = cases(&store, split, o.cases);
        if cs.is_empty() {
            let _ = writeln!(
                md,
                "## {split:?}\n\nNo clips of this split in the data set.\n"
            );
            continue;
        }
        let _ = writeln!(md, "## {:?} ({} cases)\n", split, cs.len());
        for &frames in &o.single_lengths {
            let real_emb: Vec<Vec<f32>> = cs
                .iter()
                .map(|c| judges.embed(&fit_length(&store, c.real, frames)))
                .collect::<anyhow::Result<_>>()?;
            let all_names = [
                "Real",
                "Real through the VAE (encode, decode)",
                "Ours",
                "No style (w_s = 0)",
                "Copy of reference",
            ];
            let names = if o.sections == Sections::Vae {
                &all_names[..2]
            } else {
                &all_names[..]
            };
            let mut rows: Vec<Row> = (0..names.len()).map(|_| Row::default()).collect();
            for &seed in &o.seeds {
                let mut per_row: Vec<SeedRow> =
                    (0..names.len()).map(|_| SeedRow::default()).collect();
                for c in &cs {
                    let emb = text
                        .encode(&[captions::canonical(c.content)])
                        .map_err(|e| anyhow::anyhow!("{e}"))?[0];
                    let code = model
                        .encode_style(&fit_length(
                            &store,
                            c.reference,
                            store.index.clips[c.reference].frames,
                        ))
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                    let mut cond = model.conditions(frames);
                    cond.set_text(0..cond.tokens, &emb);
                    cond.set_style(0..cond.tokens, &code);
                    let real = fit_length(&store, c.real, frames);
                    let round_trip = model
                        .encode_motion(&real)
                        .and_then(|z| model.decode(&z, frames, 512))
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                    let mut outs = vec![real, round_trip];
                    if names.len() > 2 {
                        outs.push(sample(&cond, frames, seed, o.guidance.w_style)?);
                        outs.push(sample(&cond, frames, seed, 0.0)?);
                        outs.push(fit_length(&store, c.reference, frames));
                    }
                    for (r, f) in outs.iter().enumerate() {
                        // Rows 1–3 are the model's output: judge what the app would export.
                        let (f, raw_skate, skate) =
                            exported(f, o.foot_lock && (1..=3).contains(&r))?;
                        let row = &mut per_row[r];
                        row.style.push(judges.probs(&judges.style, &f)?);
                        row.labels.push(c.style);
                        row.content.push(judges.probs(&judges.content, &f)?);
                        if let Some(j) = &judges_all {
                            row.style_all.push(j.probs(&j.style, &f)?);
                            row.content_all.push(j.probs(&j.content, &f)?);
                        }
                        row.embed.push(judges.embed(&f)?);
                        row.skate.push(skate as f64);
                        row.raw_skate.push(raw_skate as f64);
                    }
                }
                for (
                    r,
                    SeedRow {
                        style: sp,
                        labels,
                        content: cp,
                        style_all,
                        content_all,
                        embed: emb,
                        skate,
                        raw_skate,
                    },
                ) in per_row.into_iter().enumerate()
                {
                    let contents: Vec<usize> = cs.iter().map(|c| c.content).collect();
                    rows[r].sra1.push(top_k_accuracy(&sp, &labels, 1) as f64);
                    if judges_all.is_some() {
                        rows[r]
                            .sra1_all
                            .push(top_k_accuracy(&style_all, &labels, 1) as f64);
                        rows[r]
                            .content_all
                            .push(top_k_accuracy(&content_all, &contents, 1) as f64);
                    }
                    rows[r].sra2.push(top_k_accuracy(&sp, &labels, 2) as f64);
                    rows[r].sra3.push(top_k_accuracy(&sp, &labels, 3) as f64);
                    rows[r]
                        .content
                        .push(top_k_accuracy(&cp, &contents, 1) as f64);
                    rows[r].fid.push(frechet_distance(&emb, &real_emb));
                    rows[r]
                        .skate
                        .push(skate.iter().sum::<f64>() / skate.len() as f64);
                    rows[r]
                        .raw_skate
                        .push(raw_skate.iter().sum::<f64>() / raw_skate.len() as f64);
                }
            }
            let _ = writeln!(md, "### Single style, {frames} frames\n");
            let (extra_head, extra_rule) = match &judges_all {
                Some(j) => (
                    format!(
                        " SRA top-1, {}-label judge | content acc, {}-label judge |",
                        j.style.classes, j.content.classes
                    ),
                    "---|---|",
                ),
                None => (String::new(), ""),
            };
            let _ = writeln!(md, "| row | SRA top-1 | top-2 | top-3 | content acc | FID | foot skating | skating without cleanup |{extra_head}\n|---|---|---|---|---|---|---|---|{extra_rule}");
            for (name, r) in names.iter().zip(&rows) {
                let extra = if judges_all.is_some() {
                    format!(" {} | {} |", cell(&r.sra1_all), cell(&r.content_all))
                } else {
                    String::new()
                };
                let _ = writeln!(
                    md,
                    "| {name} | {} | {} | {} | {} | {} | {} | {} |{extra}",
                    cell(&r.sra1),
                    cell(&r.sra2),
                    cell(&r.sra3),
                    cell(&r.content),
                    cell(&r.fid),
                    cell(&r.skate),
                    cell(&r.raw_skate)
                );
            }
            let _ = writeln!(md);
        }
        let switch_lengths: &[usize] = if o.sections == Sections::Vae {
            &[]
        } else {
            &o.switch_lengths
        };
        for &frames in switch_lengths {
            let b = frames / 2;
            // The Real row: two real clips cut together at b (the case's clip in style A, then the
            // style-B reference), so the switch is instantaneous. Its delay and leak are what the
            // judge reads for a perfect switch (a 41-frame window straddles b).
            let names = [
                "Real (two clips cut at b)",
                "Ours (two references)",
                "One global style vector",
            ];
            let mut stats: Vec<[Vec<f64>; 5]> =
                (0..names.len()).map(|_| Default::default()).collect();
            for &seed in &o.seeds {
                let mut acc: Vec<[Vec<f64>; 5]> =
                    (0..names.len()).map(|_| Default::default()).collect();
                for (ci, c) in cs.iter().enumerate() {
                    let emb = text
                        .encode(&[captions::canonical(c.content)])
                        .map_err(|e| anyhow::anyhow!("{e}"))?[0];
                    let ca = model
                        .encode_style(&fit_length(
                            &store,
                            c.reference,
                            store.index.clips[c.reference].frames,
                        ))
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                    let cb = model
                        .encode_style(&fit_length(
                            &store,
                            c.second,
                            store.index.clips[c.second].frames,
                        ))
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                    let (sa, sb) = (c.style, store.index.clips[c.second].style);
                    let global: Vec<f32> = ca.iter().zip(&cb).map(|(x, y)| 0.5 * (x + y)).collect();
                    for (r, acc_r) in acc.iter_mut().enumerate() {
                        let mut cond = model.conditions(frames);
                        cond.set_text(0..cond.tokens, &emb);
                        let bt = b / 4;
                        let f = if r == 0 {
                            let mut joined = fit_length(&store, c.real, b);
                            joined
                                .data
                                .extend(fit_length(&store, c.second, frames - b).data);
                            joined.frames = frames;
                            joined
                        } else {
                            if r == 1 {
                                cond.set_style(0..bt, &ca);
                                cond.set_style(bt..cond.tokens, &cb);
                            } else {
                                cond.set_style(0..cond.tokens, &global);
                            }
                            let f = sample(&cond, frames, seed, o.guidance.w_style)?;
                            exported(&f, o.foot_lock)?.0
                        };
                        let seg = |s: usize, e: usize| Features {
                            data: f.data[s * FEATURE_DIM..e * FEATURE_DIM].to_vec(),
                            frames: e - s,
                        };
                        let pa = judges.probs(&judges.style, &seg(0, b))?;
                        let pb = judges.probs(&judges.style, &seg(b, frames))?;
                        let mut windows = Vec::new();
                        let mut start = 0;
                        while start + 41 <= frames {
                            let p = judges.probs(&judges.style, &seg(start, start + 41))?;
                            windows.push((start + 20, p[sa], p[sb]));
                            start += 4;
                        }
                        let m = switch_measures(&windows, b, (pa[sa], pa[sb]), (pb[sa], pb[sb]));
                        let sra_a = top_k_accuracy(&[pa], &[sa], 1) as f64;
                        let sra_b = top_k_accuracy(&[pb], &[sb], 1) as f64;
                        acc_r[0].push(sra_a);
                        acc_r[1].push(sra_b);
                        acc_r[2].push(m.leak as f64);
                        acc_r[3].push(m.delay.unwrap_or(f32::NAN) as f64);
                        acc_r[4].push(m.delay.is_none() as u8 as f64);
                        let margins: Vec<String> = windows
                            .iter()
                            .map(|(_, a, b)| format!("{:.3}", b - a))
                            .collect();
                        let _ = writeln!(
                            details,
                            "{split:?},{frames},{seed},{ci},{},{},{},{},{},{:.4},{},{}",
                            STYLES[sa],
                            STYLES[sb],
                            r,
                            sra_a,
                            sra_b,
                            m.leak,
                            m.delay.map_or(String::new(), |d| d.to_string()),
                            margins.join(";")
                        );
                    }
                }
                for (r, a) in acc.iter().enumerate() {
                    for (k, v) in a.iter().enumerate() {
                        let vals: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
                        let mean = if vals.is_empty() {
                            f64::NAN
                        } else {
                            vals.iter().sum::<f64>() / vals.len() as f64
                        };
                        stats[r][k].push(mean);
                    }
                }
            }
            let _ = writeln!(md, "### Two styles switching at frame {b} of {frames}\n");
            let _ = writeln!(md, "| row | segment SRA [0,b) | segment SRA [b,N) | leak | mean delay (frames) | fail |\n|---|---|---|---|---|---|");
            for (name, s) in names.iter().zip(&stats) {
                let delay: Vec<f64> = s[3].iter().copied().filter(|x| x.is_finite()).collect();
                let _ = writeln!(
                    md,
                    "| {name} | {} | {} | {} | {} | {} |",
                    cell(&s[0]),
                    cell(&s[1]),
                    cell(&s[2]),
                    if delay.is_empty() {
                        "—".into()
                    } else {
                        cell(&delay)
                    },
                    cell(&s[4])
                );
            }
            let _ = writeln!(md);
        }
    }
    if o.sections == Sections::All {
        let wide = judges_all.as_ref().unwrap_or(&judges);
        if !o.withheld_styles.is_empty() {
            md.push_str(&withheld_section(&cx, wide, &mut text)?);
        }
        md.push_str(&new_actions_section(&cx, wide, &mut text)?);
        md.push_str(&manner_section(&cx, &mut text)?);
    }
    crate::io::write_atomic(&o.out, md.as_bytes())?;
    if let Some(p) = &o.details {
        crate::io::write_atomic(p, details.as_bytes())?;
    }
    Ok(md)
}

/// Walk references the generator never trained on, one per (data set, style): a held-out take, or a
/// take of a held-out pair (dataset 2's walk × elderly). With each, another real walk of the same data
/// set and style for the Real row, when there is one.
fn manner_references(store: &FeatureStore) -> Vec<(usize, Option<usize>)> {
    let clips = &store.index.clips;
    let walk = crate::io::dataset::CONTENTS
        .iter()
        .position(|c| *c == "walk")
        .expect("walk is a content");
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

/// What the sections after the tables share: the data, the model, the options and the sampler.
struct SectionContext<'a> {
    store: &'a FeatureStore,
    model: &'a Model,
    o: &'a EvalOptions,
    sample: &'a SampleFn<'a>,
}

impl SectionContext<'_> {
    /// A `frames`-long generation of `content`'s first caption in the style of clip `reference`, as the
    /// app exports it.
    fn styled(
        &self,
        text: &mut TextEncoder,
        content: usize,
        reference: usize,
        frames: usize,
        seed: u64,
        w_style: f32,
    ) -> anyhow::Result<Features> {
        let emb = text
            .encode(&[captions::canonical(content)])
            .map_err(|e| anyhow::anyhow!("{e}"))?[0];
        let clip = &self.store.index.clips[reference];
        let code = self
            .model
            .encode_style(&fit_length(self.store, reference, clip.frames))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut cond = self.model.conditions(frames);
        cond.set_text(0..cond.tokens, &emb);
        cond.set_style(0..cond.tokens, &code);
        let (f, _, _) = exported(
            &(self.sample)(&cond, frames, seed, w_style)?,
            self.o.foot_lock,
        )?;
        Ok(f)
    }
}

fn argmax(p: &[f32]) -> usize {
    (0..p.len())
        .max_by(|&a, &b| p[a].total_cmp(&p[b]))
        .unwrap_or(0)
}

/// Content accuracy on dataset 1's actions that dataset 2 lacks (walk back or sideways, dash, bow, the
/// goodbyes, guide, and the normal-only call, respond, punch, kick, slash, dances): one generation per
/// action and seed from its first caption, with the style of a real clip of that action (a held-out one
/// where there is one), judged by a content classifier that knows dataset 1's contents.
fn new_actions_section(
    cx: &SectionContext,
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
            let f = cx.styled(text, c, real, frames, seed, o.guidance.w_style)?;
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
fn withheld_section(
    cx: &SectionContext,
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
            let f = cx.styled(text, content, r, frames, seed, o.guidance.w_style)?;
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

type SampleFn<'a> =
    dyn Fn(&crate::inference::Conditions, usize, u64, f32) -> anyhow::Result<Features> + 'a;

/// The manner-retrieval section (`train::manner`): one walk generated per unseen reference, ranked
/// among all references by a descriptor of joint positions and speeds that no network computes.
fn manner_section(cx: &SectionContext, text: &mut TextEncoder) -> anyhow::Result<String> {
    use super::manner::{descriptor, retrieval, Retrieval};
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
    let describe = |f: &Features| -> anyhow::Result<Vec<f32>> {
        let m =
            features::decode(f, crate::motion::FPS as f32, Default::default()).context("decode")?;
        Ok(descriptor(&m))
    };
    let clips = &store.index.clips;
    let ref_desc: Vec<Vec<f32>> = refs
        .iter()
        .map(|&(r, _)| describe(&fit_length(store, r, clips[r].frames)))
        .collect::<anyhow::Result<_>>()?;
    let walk = crate::io::dataset::CONTENTS
        .iter()
        .position(|c| *c == "walk")
        .expect("walk is a content");
    let mut rows: Vec<(String, Vec<Retrieval>)> = Vec::new();
    // Real: another take of each reference's style (only where every reference has one).
    if refs.iter().all(|(_, t)| t.is_some()) {
        let q: Vec<Vec<f32>> = refs
            .iter()
            .map(|&(_, t)| {
                let t = t.expect("checked");
                describe(&fit_length(store, t, clips[t].frames))
            })
            .collect::<anyhow::Result<_>>()?;
        rows.push((
            "Real (another take of the reference's style)".into(),
            vec![retrieval(&q, &ref_desc)],
        ));
    }
    for (name, ws) in [("Ours", o.guidance.w_style), ("No style (w_s = 0)", 0.0)] {
        let mut per_seed = Vec::new();
        for &seed in &o.seeds {
            let mut q = Vec::with_capacity(refs.len());
            for &(r, _) in &refs {
                q.push(describe(&cx.styled(text, walk, r, frames, seed, ws)?)?);
            }
            per_seed.push(retrieval(&q, &ref_desc));
        }
        rows.push((name.into(), per_seed));
    }
    let names: Vec<String> = refs
        .iter()
        .map(|&(r, _)| format!("{} ({})", STYLES[clips[r].style], clips[r].dataset))
        .collect();
    let _ = writeln!(
        md,
        "{} walk references the generator never trained on, one per data set × style: {}. For each, a \
         {frames}-frame walk (\"{}\") in its style is generated and ranked among all references by the \
         distance of `train::manner` descriptors (joint positions in the character's frame: means and \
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
    let _ = writeln!(
        md,
        "| row | top-1 | top-3 | own / other distance | spread | top-1, dataset-2 refs | top-1, dataset-1 refs |\n|---|---|---|---|---|---|---|"
    );
    for (name, rs) in &rows {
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
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// Tuning cases (`--tune`) take everything from the training split: the judged clip, its style
    /// reference (same style, another action) and the second style's reference.
    #[test]
    fn tuning_cases_stay_in_the_training_split() {
        let data = tempfile::tempdir().unwrap();
        crate::train::data_build::build(Path::new("tests/fixtures/bandai"), data.path()).unwrap();
        let store = FeatureStore::open(data.path()).unwrap();
        let clips = &store.index.clips;
        let cs = cases(&store, Split::Train, 8);
        assert!(!cs.is_empty());
        for c in &cs {
            for i in [c.real, c.reference, c.second] {
                assert_eq!(clips[i].split, Split::Train);
                assert!(!clips[i].mirrored);
            }
            assert_eq!(clips[c.reference].style, c.style);
            assert_ne!(clips[c.reference].content, c.content);
            assert_ne!(clips[c.second].style, c.style);
        }
        // The fixtures hold no held-out take, so there is nothing to judge there.
        assert!(cases(&store, Split::HeldOutTake, 8).is_empty());
    }
}
