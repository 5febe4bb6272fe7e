//! Linear probes of what the style encoder's codes carry.

use super::judges::fit_length;
use crate::inference::Model;
use crate::io::dataset::{Split, STYLES};
use crate::train::data_build::FeatureStore;
use std::fmt::Write as _;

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
        Ok(crate::train::metrics::linear_probe(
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
    let model_eraser = crate::train::erase::Eraser {
        proj: enc.eraser_proj.flatten_all()?.to_vec1()?,
        center: enc.eraser_center.flatten_all()?.to_vec1()?,
    };
    let mut variants: Vec<(&'static str, crate::train::erase::Eraser)> = Vec::new();
    if enc.has_eraser()? {
        variants.push(("erased by the model's eraser (what SAM sees)", model_eraser));
    } else {
        let e = crate::train::erase::fit(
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

/// The probes' section of the report (empty of numbers without held-out takes to score them on).
pub(super) fn section(probes: &Probes) -> String {
    let mut md = String::new();
    if probes.test_clips == 0 {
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
    md
}
