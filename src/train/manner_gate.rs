//! Fits the manner term's gate ([`MannerGate`]) on the training clips: each action's mean posture
//! statistics, which actions hold a body part alike, and a linear discriminant that names a clip's
//! action from its statistics whatever its manner (it is fitted on every clip as captured and in a
//! made manner of the training range).

use crate::inference::manner::{
    gate_features, posture_distance, MannerGate, MannerStats, MANNER_SLOTS,
};
use crate::inference::Model;
use crate::io::dataset::Split;
use crate::model::config::STYLE_SLOTS;
use crate::motion::features::{self, Features};
use crate::train::augment::{Manner, Range};
use crate::train::batch::Rng;
use crate::train::data_build::FeatureStore;

/// Two actions hold a part alike when their means lie closer on it than this fraction of the
/// median distance of an action's own clips (any manner) to their mean. At 0 a part passes only
/// for a reference of the prompted action itself. At 0.3 a related action's parts pass too (a
/// turning walk's arms for a walk, a wave's standing legs for a raised hand): on the held-out-styles
/// variant their SRA rises to 1.00, but the held-out pairs' FID rises by 39 % and their content falls
/// below 0.70, so the shipped gate keeps to the action itself (the model card's "The manner term").
pub const SAME_FRACTION: f32 = 0.0;

/// Shrinkage of the pooled covariance toward its mean variance: the statistics have more
/// dimensions than actions have clips in every manner.
const SHRINK: f64 = 0.1;

/// Clips shorter than this are left out: their statistics are a fraction of a step.
const MIN_FRAMES: usize = 32;

fn quantile(v: &mut [f32], q: f64) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Statistics of clip `i`, as captured or in `manner`.
fn stats_of(
    store: &FeatureStore,
    model: &Model,
    i: usize,
    manner: Option<&Manner>,
) -> anyhow::Result<MannerStats> {
    let c = &store.index.clips[i];
    let mut f = Features {
        data: store.clip(i).to_vec(),
        frames: c.frames,
    };
    if let Some(m) = manner {
        let motion = features::decode(&f, crate::motion::FPS as f32, Default::default())?;
        f = features::encode(&m.apply(&motion))?;
    }
    model
        .manner_of(&f)
        .map_err(|e| anyhow::anyhow!("clip {}: {e}", c.name))
}

/// Clips of `split` from the given datasets (all when empty) long enough to fit on.
fn clips_of(store: &FeatureStore, split: Split, datasets: &[u8]) -> Vec<usize> {
    store
        .index
        .clips
        .iter()
        .enumerate()
        .filter(|(_, c)| {
            c.split == split
                && (datasets.is_empty() || datasets.contains(&c.dataset))
                && c.frames >= MIN_FRAMES
        })
        .map(|(i, _)| i)
        .collect()
}

/// Solves `a x = b` for symmetric positive definite `a` (`n × n`, row-major) by Cholesky.
fn solve_spd(a: &[f64], n: usize, b: &[f64]) -> anyhow::Result<Vec<f64>> {
    let mut l = vec![0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            if i == j {
                let d = a[i * n + i] - s;
                anyhow::ensure!(d > 0.0, "the covariance is not positive definite");
                l[i * n + i] = d.sqrt();
            } else {
                l[i * n + j] = (a[i * n + j] - s) / l[j * n + j];
            }
        }
    }
    let mut y = vec![0f64; n];
    for i in 0..n {
        let s: f64 = (0..i).map(|k| l[i * n + k] * y[k]).sum();
        y[i] = (b[i] - s) / l[i * n + i];
    }
    let mut x = vec![0f64; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| l[k * n + i] * x[k]).sum();
        x[i] = (y[i] - s) / l[i * n + i];
    }
    Ok(x)
}

/// The gate of `model` fitted on the training clips of the given Bandai datasets (all when empty).
pub fn fit(store: &FeatureStore, model: &Model, datasets: &[u8]) -> anyhow::Result<MannerGate> {
    let names = &store.index.contents;
    let train = clips_of(store, Split::Train, datasets);
    anyhow::ensure!(
        !train.is_empty(),
        "no training clips to fit the manner gate on"
    );
    let mut rng = Rng(11);
    // (action, statistics, as captured)
    let mut samples: Vec<(usize, MannerStats, bool)> = Vec::new();
    for &i in &train {
        let a = store.index.clips[i].content;
        samples.push((a, stats_of(store, model, i, None)?, true));
        let m = Manner::sample(&mut rng, Range::Train);
        samples.push((a, stats_of(store, model, i, Some(&m))?, false));
    }
    let present: Vec<usize> = (0..names.len())
        .filter(|&a| samples.iter().any(|(c, _, _)| *c == a))
        .collect();
    let k = present.len();
    anyhow::ensure!(k >= 2, "the manner gate needs clips of two actions or more");
    // Each action's mean statistics over its clips as captured.
    let actions: Vec<MannerStats> = present
        .iter()
        .map(|&a| {
            let own: Vec<&MannerStats> = samples
                .iter()
                .filter(|(c, _, plain)| *c == a && *plain)
                .map(|(_, s, _)| s)
                .collect();
            let avg = |pick: fn(&MannerStats) -> &Vec<Vec<f32>>| -> Vec<Vec<f32>> {
                (0..STYLE_SLOTS)
                    .map(|s| {
                        (0..pick(own[0])[s].len())
                            .map(|j| {
                                own.iter().map(|o| pick(o)[s][j]).sum::<f32>() / own.len() as f32
                            })
                            .collect()
                    })
                    .collect()
            };
            MannerStats {
                mean: avg(|s| &s.mean),
                std: avg(|s| &s.std),
            }
        })
        .collect();
    let class = |a: usize| present.iter().position(|&p| p == a).expect("present");
    let mut same_below = vec![0.0; STYLE_SLOTS];
    for s in MANNER_SLOTS {
        let mut own: Vec<f32> = samples
            .iter()
            .map(|(a, st, _)| posture_distance(st, &actions[class(*a)], s))
            .collect();
        same_below[s.index()] = SAME_FRACTION * quantile(&mut own, 0.5);
    }
    // The discriminant, in standardized coordinates.
    let xs: Vec<Vec<f32>> = samples.iter().map(|(_, s, _)| gate_features(s)).collect();
    let d = xs[0].len();
    let n = xs.len() as f64;
    let mut center = vec![0f64; d];
    for x in &xs {
        for (c, v) in center.iter_mut().zip(x) {
            *c += f64::from(*v) / n;
        }
    }
    let mut var = vec![0f64; d];
    for x in &xs {
        for j in 0..d {
            var[j] += (f64::from(x[j]) - center[j]).powi(2) / n;
        }
    }
    let scale: Vec<f64> = var.iter().map(|v| 1.0 / v.sqrt().max(1e-6)).collect();
    let z: Vec<Vec<f64>> = xs
        .iter()
        .map(|x| {
            (0..d)
                .map(|j| (f64::from(x[j]) - center[j]) * scale[j])
                .collect()
        })
        .collect();
    let mut means = vec![vec![0f64; d]; k];
    let mut counts = vec![0f64; k];
    for ((a, _, _), x) in samples.iter().zip(&z) {
        let c = class(*a);
        counts[c] += 1.0;
        for j in 0..d {
            means[c][j] += x[j];
        }
    }
    for (m, c) in means.iter_mut().zip(&counts) {
        m.iter_mut().for_each(|v| *v /= c);
    }
    let mut cov = vec![0f64; d * d];
    for ((a, _, _), x) in samples.iter().zip(&z) {
        let m = &means[class(*a)];
        let r: Vec<f64> = (0..d).map(|j| x[j] - m[j]).collect();
        for i in 0..d {
            for j in 0..=i {
                cov[i * d + j] += r[i] * r[j] / n;
            }
        }
    }
    for i in 0..d {
        for j in 0..i {
            cov[j * d + i] = cov[i * d + j];
        }
    }
    let mean_var = (0..d).map(|i| cov[i * d + i]).sum::<f64>() / d as f64;
    for i in 0..d {
        for j in 0..d {
            cov[i * d + j] *= 1.0 - SHRINK;
        }
        cov[i * d + i] += SHRINK * mean_var;
    }
    let mut coef = Vec::with_capacity(k);
    let mut bias = Vec::with_capacity(k);
    for m in &means {
        let w = solve_spd(&cov, d, m)?;
        bias.push((-0.5 * w.iter().zip(m).map(|(a, b)| a * b).sum::<f64>()) as f32);
        coef.push(w.iter().map(|v| *v as f32).collect::<Vec<f32>>());
    }
    let mut gate = MannerGate {
        actions: present
            .iter()
            .zip(actions)
            .map(|(&a, m)| (names[a].clone(), m))
            .collect(),
        same_below,
        center: center.iter().map(|v| *v as f32).collect(),
        scale: scale.iter().map(|v| *v as f32).collect(),
        coef,
        bias,
        calibration: Vec::new(),
    };
    gate.calibration = calibrate(store, model, &gate, &present, datasets)?;
    Ok(gate)
}

/// How well the discriminant names the action of held-out takes, as captured and in made manners
/// of the held-out range (no fitted clip was put in one), and how much of the term a held-out take
/// passes under its own action's prompt and under another's.
fn calibrate(
    store: &FeatureStore,
    model: &Model,
    gate: &MannerGate,
    present: &[usize],
    datasets: &[u8],
) -> anyhow::Result<Vec<String>> {
    let held: Vec<usize> = clips_of(store, Split::HeldOutTake, datasets)
        .into_iter()
        .filter(|&i| present.contains(&store.index.clips[i].content))
        .collect();
    let mut lines = vec![format!(
        "linear discriminant over {} statistics of {} actions, fitted on the training clips as \
         captured and each in one made manner of the training range (shrinkage {SHRINK})",
        gate.center.len(),
        present.len()
    )];
    if held.is_empty() {
        return Ok(lines);
    }
    let mut rng = Rng(23);
    for (label, range) in [
        ("as captured", None),
        ("in held-out-range made manners", Some(Range::HeldOut)),
    ] {
        let (mut hits, mut own_w, mut other_w, mut others) = (0usize, 0f64, 0f64, 0usize);
        for &i in &held {
            let manner = range.map(|r| Manner::sample(&mut rng, r));
            let s = stats_of(store, model, i, manner.as_ref())?;
            let p = gate.action_probabilities(&s);
            let truth = present
                .iter()
                .position(|&a| a == store.index.clips[i].content)
                .expect("present");
            let best = (0..p.len())
                .max_by(|&a, &b| p[a].total_cmp(&p[b]))
                .unwrap_or(0);
            hits += usize::from(best == truth);
            let mean_w = |w: [f32; STYLE_SLOTS]| {
                MANNER_SLOTS
                    .iter()
                    .map(|s| f64::from(w[s.index()]))
                    .sum::<f64>()
                    / MANNER_SLOTS.len() as f64
            };
            own_w += mean_w(gate.weights(Some(&gate.actions[truth].0), &s));
            for (b, (name, _)) in gate.actions.iter().enumerate() {
                if b != truth {
                    other_w += mean_w(gate.weights(Some(name), &s));
                    others += 1;
                }
            }
        }
        let n = held.len() as f64;
        lines.push(format!(
            "{} held-out takes {label}: action named right {:.1} %; mean share of the term under \
             their own action's prompt {:.2}, under another action's {:.2}",
            held.len(),
            100.0 * hits as f64 / n,
            own_w / n,
            other_w / others.max(1) as f64
        ));
    }
    Ok(lines)
}
