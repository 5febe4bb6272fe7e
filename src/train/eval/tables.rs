//! One split's tables: single style at each length, and two styles switching at the mid-point.

use super::cases::{cases, Case};
use super::judges::{exported, exported_with_quality, fit_length, Judges};
use super::{cell, Context, Sections};
use super::{set_manner, Weights};
use crate::io::dataset::{Split, STYLES};
use crate::model::text::TextEncoder;
use crate::motion::features::{Features, FEATURE_DIM};
use crate::train::captions;
use crate::train::metrics::{frechet_distance, switch_measures, top_k_accuracy, SwitchMeasures};
use crate::train::motion_quality::MotionQuality;
use std::fmt::Write as _;

/// The first line of the details CSV (`EvalOptions::details`).
pub(super) const DETAILS_HEADER: &str =
    "split,frames,seed,case,style_a,style_b,row,sra_a,sra_b,leak,delay,margins\n";

/// The single-style rows; the decoder alone (`Sections::Vae`) judges the first two.
const SINGLE_ROWS: [&str; 5] = [
    "Real",
    "Real through the VAE (encode, decode)",
    "Ours",
    "No style (w_s = 0)",
    "Copy of reference",
];

/// The two-style rows, in the details CSV's `row` order.
const SWITCH_ROWS: [&str; 3] = [
    "Real (two clips cut at b)",
    "Ours (two references)",
    "One global style vector",
];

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
    /// Motion quality as exported and before the cleanup, with whether the case is a gait.
    quality: Vec<(MotionQuality, MotionQuality, bool)>,
}

/// Per row: one value per seed of every column.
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
    /// As exported, then before the cleanup: [jerk, high-frequency share, gait periodicity, slide].
    quality: [Vec<f64>; 4],
    raw_quality: [Vec<f64>; 4],
}

/// Per seed: the mean over cases of each motion-quality measure (periodicity over gait cases only,
/// slide over cases with a flat-foot frame).
fn quality_means(q: &[(MotionQuality, bool)]) -> [f64; 4] {
    let mean = |v: Vec<f64>| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    [
        mean(q.iter().map(|(m, _)| m.jerk as f64).collect()),
        mean(q.iter().map(|(m, _)| m.high_frequency as f64).collect()),
        mean(
            q.iter()
                .filter(|(_, gait)| *gait)
                .filter_map(|(m, _)| m.periodicity.map(f64::from))
                .collect(),
        ),
        mean(
            q.iter()
                .filter_map(|(m, _)| m.slide.map(f64::from))
                .collect(),
        ),
    ]
}

impl Row {
    /// One seed's values from its judgements; the wide judges' columns only when there are some.
    fn add_seed(&mut self, s: SeedRow, contents: &[usize], real_emb: &[Vec<f32>], all: bool) {
        self.sra1
            .push(top_k_accuracy(&s.style, &s.labels, 1) as f64);
        if all {
            self.sra1_all
                .push(top_k_accuracy(&s.style_all, &s.labels, 1) as f64);
            self.content_all
                .push(top_k_accuracy(&s.content_all, contents, 1) as f64);
        }
        self.sra2
            .push(top_k_accuracy(&s.style, &s.labels, 2) as f64);
        self.sra3
            .push(top_k_accuracy(&s.style, &s.labels, 3) as f64);
        self.content
            .push(top_k_accuracy(&s.content, contents, 1) as f64);
        self.fid.push(frechet_distance(&s.embed, real_emb));
        self.skate
            .push(s.skate.iter().sum::<f64>() / s.skate.len() as f64);
        self.raw_skate
            .push(s.raw_skate.iter().sum::<f64>() / s.raw_skate.len() as f64);
        let cooked: Vec<(MotionQuality, bool)> = s.quality.iter().map(|q| (q.0, q.2)).collect();
        let raw: Vec<(MotionQuality, bool)> = s.quality.iter().map(|q| (q.1, q.2)).collect();
        for (k, v) in quality_means(&cooked).into_iter().enumerate() {
            self.quality[k].push(v);
        }
        for (k, v) in quality_means(&raw).into_iter().enumerate() {
            self.raw_quality[k].push(v);
        }
    }
}

/// Whether content `c` is a gait (its toe heights should repeat): walks and runs.
fn is_gait(c: usize) -> bool {
    let name = crate::io::dataset::CONTENTS[c];
    name.starts_with("walk") || name == "run" || name == "dash"
}

/// One split's section: a heading, its single-style tables, then (unless the decoder alone is judged,
/// which has no switch to show) its two-style tables, whose sequences also go to `details`.
pub(super) fn split_section(
    cx: &Context,
    judges: &Judges,
    judges_all: Option<&Judges>,
    text: &mut TextEncoder,
    split: Split,
    details: &mut String,
) -> anyhow::Result<String> {
    let o = cx.o;
    let mut md = String::new();
    let cs = cases(cx.store, split, o.cases);
    if cs.is_empty() {
        let _ = writeln!(
            md,
            "## {split:?}\n\nNo clips of this split in the data set.\n"
        );
        return Ok(md);
    }
    let _ = writeln!(md, "## {:?} ({} cases)\n", split, cs.len());
    let t = SplitTables {
        cx,
        judges,
        judges_all,
        split,
        cases: cs,
    };
    for &frames in &o.single_lengths {
        md.push_str(&t.single_style(text, frames)?);
    }
    let switch_lengths: &[usize] = if o.sections == Sections::Vae {
        &[]
    } else {
        &o.switch_lengths
    };
    for &frames in switch_lengths {
        md.push_str(&t.switch(text, frames, details)?);
    }
    Ok(md)
}

struct SplitTables<'a> {
    cx: &'a Context<'a>,
    judges: &'a Judges,
    judges_all: Option<&'a Judges>,
    split: Split,
    cases: Vec<Case>,
}

impl SplitTables<'_> {
    /// The single-style table at `frames`: FID against the cases' own real clips at that length.
    fn single_style(&self, text: &mut TextEncoder, frames: usize) -> anyhow::Result<String> {
        let (store, o) = (self.cx.store, self.cx.o);
        let real_emb: Vec<Vec<f32>> = self
            .cases
            .iter()
            .map(|c| self.judges.embed(&fit_length(store, c.real, frames)))
            .collect::<anyhow::Result<_>>()?;
        let names = if o.sections == Sections::Vae {
            &SINGLE_ROWS[..2]
        } else {
            &SINGLE_ROWS[..]
        };
        let contents: Vec<usize> = self.cases.iter().map(|c| c.content).collect();
        let mut rows: Vec<Row> = (0..names.len()).map(|_| Row::default()).collect();
        for &seed in &o.seeds {
            let per_row = self.single_style_seed(text, frames, seed, names.len())?;
            for (row, s) in rows.iter_mut().zip(per_row) {
                row.add_seed(s, &contents, &real_emb, self.judges_all.is_some());
            }
        }
        let mut md = self.single_style_table(frames, names, &rows);
        md.push_str(&quality_table(frames, names, &rows));
        Ok(md)
    }

    /// The judgements of the first `rows` rows at one seed, case by case.
    fn single_style_seed(
        &self,
        text: &mut TextEncoder,
        frames: usize,
        seed: u64,
        rows: usize,
    ) -> anyhow::Result<Vec<SeedRow>> {
        let (judges, o) = (self.judges, self.cx.o);
        let mut per_row: Vec<SeedRow> = (0..rows).map(|_| SeedRow::default()).collect();
        for c in &self.cases {
            let outs = self.single_style_motions(text, c, frames, seed, rows > 2)?;
            for (r, f) in outs.iter().enumerate() {
                // Rows 1–3 are the model's output: judge what the app would export.
                let e = exported_with_quality(f, o.foot_lock && (1..=3).contains(&r))?;
                let (f, raw_skate, skate) = (e.features, e.raw_skate, e.skate);
                let row = &mut per_row[r];
                row.quality
                    .push((e.quality, e.raw_quality, is_gait(c.content)));
                row.style.push(judges.probs(&judges.style, &f)?);
                row.labels.push(c.style);
                row.content.push(judges.probs(&judges.content, &f)?);
                if let Some(j) = self.judges_all {
                    row.style_all.push(j.probs(&j.style, &f)?);
                    row.content_all.push(j.probs(&j.content, &f)?);
                }
                row.embed.push(judges.embed(&f)?);
                row.skate.push(skate as f64);
                row.raw_skate.push(raw_skate as f64);
            }
        }
        Ok(per_row)
    }

    /// One case's motion per row: the real clip and its VAE round trip, then (when `generated`) Ours,
    /// No style and the copied reference.
    fn single_style_motions(
        &self,
        text: &mut TextEncoder,
        c: &Case,
        frames: usize,
        seed: u64,
        generated: bool,
    ) -> anyhow::Result<Vec<Features>> {
        let (store, model, o) = (self.cx.store, self.cx.model, self.cx.o);
        let emb = text
            .encode(&[captions::canonical(c.content)])
            .map_err(|e| anyhow::anyhow!("{e}"))?[0];
        let reference = fit_length(store, c.reference, store.index.clips[c.reference].frames);
        let code = model
            .encode_style(&reference)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut cond = model.conditions(frames);
        cond.set_text(0..cond.tokens, &emb);
        cond.set_style(0..cond.tokens, &code);
        let mut no_style = cond.clone();
        no_style.style.fill(0.0);
        no_style.has_style.fill(false);
        set_manner(self.cx, &mut cond, 0..usize::MAX, &reference, &emb)?;
        let real = fit_length(store, c.real, frames);
        let round_trip = model
            .encode_motion(&real)
            .and_then(|z| model.decode(&z, frames, 512))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut outs = vec![real, round_trip];
        if generated {
            outs.push((self.cx.sample)(&cond, frames, seed, Weights::ours(o))?);
            outs.push((self.cx.sample)(&no_style, frames, seed, Weights::NONE)?);
            outs.push(fit_length(store, c.reference, frames));
        }
        Ok(outs)
    }

    fn single_style_table(&self, frames: usize, names: &[&str], rows: &[Row]) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "### Single style, {frames} frames\n");
        let (extra_head, extra_rule) = match self.judges_all {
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
        for (name, r) in names.iter().zip(rows) {
            let extra = if self.judges_all.is_some() {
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
        md
    }

    /// The two-style table at `frames`, switching at b = frames / 2. The Real row: two real clips cut
    /// together at b (the case's clip in style A, then the style-B reference), so the switch is
    /// instantaneous. Its delay and leak are what the judge reads for a perfect switch (a 41-frame
    /// window straddles b).
    fn switch(
        &self,
        text: &mut TextEncoder,
        frames: usize,
        details: &mut String,
    ) -> anyhow::Result<String> {
        let b = frames / 2;
        let mut stats: Vec<[Vec<f64>; 5]> =
            (0..SWITCH_ROWS.len()).map(|_| Default::default()).collect();
        for &seed in &self.cx.o.seeds {
            let acc = self.switch_seed(text, frames, seed, details)?;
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
        Ok(switch_table(b, frames, &stats))
    }

    /// Per row, every case's segment SRAs, leak, delay (NaN: none) and failure at one seed; each
    /// sequence is also a line of `details`.
    fn switch_seed(
        &self,
        text: &mut TextEncoder,
        frames: usize,
        seed: u64,
        details: &mut String,
    ) -> anyhow::Result<Vec<[Vec<f64>; 5]>> {
        let (store, model, o) = (self.cx.store, self.cx.model, self.cx.o);
        let b = frames / 2;
        let mut acc: Vec<[Vec<f64>; 5]> =
            (0..SWITCH_ROWS.len()).map(|_| Default::default()).collect();
        for (ci, c) in self.cases.iter().enumerate() {
            let emb = text
                .encode(&[captions::canonical(c.content)])
                .map_err(|e| anyhow::anyhow!("{e}"))?[0];
            let whole = |clip: usize| fit_length(store, clip, store.index.clips[clip].frames);
            let code = |clip: usize| {
                model
                    .encode_style(&whole(clip))
                    .map_err(|e| anyhow::anyhow!("{e}"))
            };
            let (ca, cb) = (code(c.reference)?, code(c.second)?);
            let (sa, sb) = (c.style, store.index.clips[c.second].style);
            let global: Vec<f32> = ca.iter().zip(&cb).map(|(x, y)| 0.5 * (x + y)).collect();
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let mut cond = model.conditions(frames);
                cond.set_text(0..cond.tokens, &emb);
                let bt = b / 4;
                let f = if r == 0 {
                    let mut joined = fit_length(store, c.real, b);
                    joined
                        .data
                        .extend(fit_length(store, c.second, frames - b).data);
                    joined.frames = frames;
                    joined
                } else {
                    if r == 1 {
                        cond.set_style(0..bt, &ca);
                        cond.set_style(bt..cond.tokens, &cb);
                        set_manner(self.cx, &mut cond, 0..bt, &whole(c.reference), &emb)?;
                        set_manner(self.cx, &mut cond, bt..usize::MAX, &whole(c.second), &emb)?;
                    } else {
                        cond.set_style(0..cond.tokens, &global);
                    }
                    let f = (self.cx.sample)(&cond, frames, seed, Weights::ours(o))?;
                    exported(&f, o.foot_lock)?.0
                };
                let j = judge_switch(self.judges, &f, frames, b, sa, sb)?;
                acc_r[0].push(j.sra_a);
                acc_r[1].push(j.sra_b);
                acc_r[2].push(j.m.leak as f64);
                acc_r[3].push(j.m.delay.unwrap_or(f32::NAN) as f64);
                acc_r[4].push(j.m.delay.is_none() as u8 as f64);
                let margins: Vec<String> = j
                    .windows
                    .iter()
                    .map(|(_, a, b)| format!("{:.3}", b - a))
                    .collect();
                let _ = writeln!(
                    details,
                    "{:?},{frames},{seed},{ci},{},{},{},{},{},{:.4},{},{}",
                    self.split,
                    STYLES[sa],
                    STYLES[sb],
                    r,
                    j.sra_a,
                    j.sra_b,
                    j.m.leak,
                    j.m.delay.map_or(String::new(), |d| d.to_string()),
                    margins.join(";")
                );
            }
        }
        Ok(acc)
    }
}

/// What the style judge reads of one two-style sequence.
struct SwitchJudgement {
    sra_a: f64,
    sra_b: f64,
    m: SwitchMeasures,
    /// (centre frame, p_A, p_B) of the 41-frame windows at stride 4.
    windows: Vec<(usize, f32, f32)>,
}

/// Judges the segments [0, b) and [b, frames) of `f` (styles `sa`, `sb`) and its sliding windows.
fn judge_switch(
    judges: &Judges,
    f: &Features,
    frames: usize,
    b: usize,
    sa: usize,
    sb: usize,
) -> anyhow::Result<SwitchJudgement> {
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
    Ok(SwitchJudgement {
        sra_a,
        sra_b,
        m,
        windows,
    })
}

fn switch_table(b: usize, frames: usize, stats: &[[Vec<f64>; 5]]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "### Two styles switching at frame {b} of {frames}\n");
    let _ = writeln!(md, "| row | segment SRA [0,b) | segment SRA [b,N) | leak | mean delay (frames) | fail |\n|---|---|---|---|---|---|");
    for (name, s) in SWITCH_ROWS.iter().zip(stats) {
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
    md
}

/// Motion quality of the single-style rows (`train::motion_quality`): the real clip, its VAE round trip,
/// then the generated rows as exported and, for Ours, before the foot cleanup.
fn quality_table(frames: usize, names: &[&str], rows: &[Row]) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "### Motion quality, {frames} frames\n\nFrom joint positions after forward kinematics: jerk is the \
         median over joints of the mean ‖third difference‖ (cm/frame³); high-frequency share is the share of \
         joint-speed power above 6 Hz; gait periodicity is the toe heights' autocorrelation peak at lags of \
         0.3–2 s, over the walk and run cases; slide is the share of flat-foot frames whose toe moves more \
         than 1 cm/frame.\n"
    );
    let _ = writeln!(
        md,
        "| row | jerk | high-frequency share | gait periodicity | slide share |\n|---|---|---|---|---|"
    );
    // A seed without a gait case (or a flat-foot frame) has no value: a dash, not NaN.
    let some = |v: &[f64]| {
        if v.iter().any(|x| x.is_nan()) {
            "—".to_string()
        } else {
            cell(v)
        }
    };
    let line = |md: &mut String, name: &str, q: &[Vec<f64>; 4]| {
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} |",
            some(&q[0]),
            some(&q[1]),
            some(&q[2]),
            some(&q[3])
        );
    };
    for (r, (name, row)) in names.iter().zip(rows).enumerate() {
        if r == 2 {
            line(&mut md, "Ours (as exported)", &row.quality);
            line(&mut md, "Ours raw (no foot cleanup)", &row.raw_quality);
        } else {
            line(&mut md, name, &row.quality);
        }
    }
    let _ = writeln!(md);
    md
}
