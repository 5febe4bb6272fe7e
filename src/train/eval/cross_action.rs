//! Manner across actions: the walk reference of each unseen manner styles a run, and the run is ranked
//! among real runs of those manners. The posture statistics of a walk are not a run's, so neither path
//! can satisfy this by copying the reference: the manner has to travel from one action to another.

use super::sections::{describe_clips, generated_rows, manner_references, MannerRow};
use super::{cell, Context};
use crate::io::dataset::{Split, CONTENTS, STYLES};
use crate::model::text::TextEncoder;
use crate::train::captions;
use crate::train::manner_judge::{retrieval, Retrieval};
use std::fmt::Write as _;

/// The prompted action of the cross-action cases.
const PROMPT: &str = "run";

/// `(walk reference, real run of the same data set and style)` for every unseen walk reference whose
/// manner has a run: a held-out take where there is one.
fn cases(store: &crate::train::data_build::FeatureStore, run: usize) -> Vec<(usize, usize)> {
    let clips = &store.index.clips;
    manner_references(store)
        .into_iter()
        .filter_map(|(r, _)| {
            let runs: Vec<usize> = (0..clips.len())
                .filter(|&i| {
                    let e = &clips[i];
                    e.dataset == clips[r].dataset
                        && e.style == clips[r].style
                        && e.content == run
                        && !e.mirrored
                        && e.frames >= 60
                })
                .collect();
            runs.iter()
                .copied()
                .find(|&i| clips[i].split == Split::HeldOutTake)
                .or_else(|| runs.first().copied())
                .map(|t| (r, t))
        })
        .collect()
}

/// The "Manner across actions" section.
pub(super) fn cross_action(cx: &Context, text: &mut TextEncoder) -> anyhow::Result<String> {
    let store = cx.store;
    let clips = &store.index.clips;
    let mut md = String::from("## Manner across actions\n\n");
    let Some(run) = CONTENTS.iter().position(|c| *c == PROMPT) else {
        return Ok(md);
    };
    let cases = cases(store, run);
    if cases.len() < 3 {
        let _ = writeln!(
            md,
            "Fewer than three unseen walk references with a run of their manner ({}): nothing to rank.\n",
            cases.len()
        );
        return Ok(md);
    }
    let frames = 200;
    let (run_desc, run_move) = describe_clips(store, cases.iter().map(|&(_, t)| t))?;
    let (walk_desc, walk_move) = describe_clips(store, cases.iter().map(|&(r, _)| r))?;
    let mut rows: Vec<MannerRow> = vec![(
        "The walk reference itself".into(),
        vec![retrieval(&walk_desc, &run_desc)],
        vec![retrieval(&walk_move, &run_move)],
    )];
    let refs: Vec<usize> = cases.iter().map(|&(r, _)| r).collect();
    rows.extend(generated_rows(
        cx,
        text,
        &refs,
        run,
        frames,
        (&run_desc, &run_move),
    )?);
    let names: Vec<String> = cases
        .iter()
        .map(|&(r, _)| format!("{} ({})", STYLES[clips[r].style], clips[r].dataset))
        .collect();
    let _ = writeln!(
        md,
        "{} walk references the generator never trained on ({}) each style a {frames}-frame run (\"{}\"), \
         ranked among one real run of each of those manners by the posture descriptor and by the \
         movement descriptor of the manner retrieval above. Top-1: the run of the reference's own manner \
         is the nearest (chance {:.2}); ratio: distance to it over the mean distance to the others (1 = \
         the reference has no effect). The first row ranks the walk reference itself among the runs: how \
         much of a manner already reads the same in both actions. Mean ± 95 % CI over seeds {:?}.\n",
        cases.len(),
        names.join(", "),
        captions::canonical(run),
        1.0 / cases.len() as f32,
        cx.o.seeds
    );
    let _ = writeln!(
        md,
        "| row | posture top-1 | posture top-3 | posture own / other | movement top-1 | movement top-3 | movement own / other |\n|---|---|---|---|---|---|---|"
    );
    for (name, posture, movement) in &rows {
        let col = |rs: &[Retrieval], f: &dyn Fn(&Retrieval) -> f32| -> String {
            cell(&rs.iter().map(|r| f(r) as f64).collect::<Vec<_>>())
        };
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} |",
            col(posture, &|r| r.top1),
            col(posture, &|r| r.top3),
            col(posture, &|r| r.ratio),
            col(movement, &|r| r.top1),
            col(movement, &|r| r.top3),
            col(movement, &|r| r.ratio),
        );
    }
    let _ = writeln!(md);
    Ok(md)
}
