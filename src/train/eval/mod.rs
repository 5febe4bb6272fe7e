//! `flexmogen eval`: DESIGN.md's protocol on the held-out takes and the held-out pairs, with a Real row
//! and the baselines (no style: w_s = 0; one global style vector for the whole sequence; a copy of the
//! reference clip), single style at several lengths and two styles switching at the mid-point. Every
//! number is a mean over seeds with its 95 % confidence interval.

mod cases;
mod cross_action;
mod judges;
mod probes;
mod recovery;
mod sections;
mod tables;

pub use probes::{code_probes, Probes};

use super::data_build::FeatureStore;
use super::metrics::mean_ci95;
use crate::inference::{Model, SampleOptions};
use crate::io::dataset::Split;
use crate::model::text::TextEncoder;
use crate::motion::features::Features;
use judges::Judges;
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
    /// Weight of the training-free manner term (`inference::manner`) in the rows with a reference.
    pub manner_weight: f32,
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
    /// The style-code probes alone (manner and action read from the style encoder's codes).
    Probes,
}

/// The guidance weights of one generated row: style w_s and the manner term w_m.
#[derive(Clone, Copy, Debug)]
struct Weights {
    style: f32,
    manner: f32,
}

impl Weights {
    /// The "Ours" rows: the options' w_s and w_m.
    fn ours(o: &EvalOptions) -> Weights {
        Weights {
            style: o.guidance.w_style,
            manner: o.manner_weight,
        }
    }

    /// No reference at all.
    const NONE: Weights = Weights {
        style: 0.0,
        manner: 0.0,
    };
}

type SampleFn<'a> =
    dyn Fn(&crate::inference::Conditions, usize, u64, Weights) -> anyhow::Result<Features> + 'a;

/// What every part of the report shares: the data, the model, the options and the sampler.
struct Context<'a> {
    store: &'a FeatureStore,
    model: &'a Model,
    o: &'a EvalOptions,
    sample: &'a SampleFn<'a>,
    /// The model's actions, to place a prompt for the manner gate as the app does.
    vocab: Option<&'a crate::model::vocabulary::VocabularyIndex>,
}

/// Sets `reference`'s posture statistics as the manner target of every body part over `tokens`
/// (used by the sampler when the manner weight is not 0), each part gated by how near the
/// reference's part lies to the posture of the action `prompt` names ([`Model::manner_weights`]).
fn set_manner(
    cx: &Context,
    cond: &mut crate::inference::Conditions,
    tokens: std::ops::Range<usize>,
    reference: &Features,
    prompt: &[f32],
) -> anyhow::Result<()> {
    let stats = cx
        .model
        .manner_of(reference)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let action = cx.vocab.and_then(|v| v.known_action(prompt));
    let w = cx.model.manner_weights(action.as_deref(), &stats);
    for s in crate::inference::manner::MANNER_SLOTS {
        cond.manner
            .set_gated(tokens.clone(), s, &stats, w[s.index()]);
    }
    Ok(())
}

/// A mean with its 95 % CI half-width (the mean alone where a single seed gives no interval).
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
    let judges = Judges::load(&o.classifiers, &store)?;
    let judges_all = match &o.classifiers_all {
        Some(p) => Some(Judges::load(p, &store)?),
        None => None,
    };
    let mut text =
        TextEncoder::load(TextEncoder::default_dir()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut md = header(o, &model);
    let sample = |cond: &crate::inference::Conditions,
                  frames: usize,
                  seed: u64,
                  w: Weights|
     -> anyhow::Result<Features> {
        let mut opts = SampleOptions::default();
        opts.ddim.steps = o.steps;
        opts.ddim.seed = seed;
        opts.guidance = o.guidance;
        opts.guidance.w_style = w.style;
        opts.manner_weight = w.manner;
        model
            .generate(cond, frames, &opts, &mut |_| {}, &|| false)
            .map_err(|e| anyhow::anyhow!("{e}"))
    };
    // The vocabulary was read with the weights.
    let vocab = match model.vocabulary.clone() {
        Some(v) => Some(
            crate::model::vocabulary::VocabularyIndex::build(v, &mut text)
                .map_err(|e| anyhow::anyhow!(e))?,
        ),
        None => None,
    };
    let cx = Context {
        store: &store,
        model: &model,
        o,
        sample: &sample,
        vocab: vocab.as_ref(),
    };
    // Both section sets judge withheld styles and new actions with the widest judges there are.
    let wide = judges_all.as_ref().unwrap_or(&judges);
    if o.sections == Sections::Unseen {
        if !o.withheld_styles.is_empty() {
            md.push_str(&sections::withheld(&cx, wide, &mut text)?);
        }
        md.push_str(&sections::manner(&cx, &mut text)?);
        md.push_str(&cross_action::cross_action(&cx, &mut text)?);
        md.push_str(&recovery::recovery(&cx, &mut text)?);
        crate::io::write_atomic(&o.out, md.as_bytes())?;
        return Ok(md);
    }
    let probes = code_probes(&model, &store)?;
    if o.sections != Sections::Vae {
        md.push_str(&probes::section(&probes));
    }
    if o.sections == Sections::Probes {
        crate::io::write_atomic(&o.out, md.as_bytes())?;
        return Ok(md);
    }
    let mut details = String::from(tables::DETAILS_HEADER);
    for &split in &o.splits {
        md.push_str(&tables::split_section(
            &cx,
            &judges,
            judges_all.as_ref(),
            &mut text,
            split,
            &mut details,
        )?);
    }
    if o.sections == Sections::All {
        if !o.withheld_styles.is_empty() {
            md.push_str(&sections::withheld(&cx, wide, &mut text)?);
        }
        md.push_str(&sections::new_actions(&cx, wide, &mut text)?);
        md.push_str(&sections::manner(&cx, &mut text)?);
        md.push_str(&cross_action::cross_action(&cx, &mut text)?);
        md.push_str(&recovery::recovery(&cx, &mut text)?);
    }
    crate::io::write_atomic(&o.out, md.as_bytes())?;
    if let Some(p) = &o.details {
        crate::io::write_atomic(p, details.as_bytes())?;
    }
    Ok(md)
}

/// The report's title and the settings every number depends on.
fn header(o: &EvalOptions, model: &Model) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Evaluation\n");
    let _ = writeln!(
        md,
        "Model `{}`; {} cases per split, seeds {:?}, {} DDIM steps, w_c = {}, w_s = {} ({}). Mean ± 95 % CI over \
         seeds. Generated by `flexmogen eval` (DESIGN.md protocol; see `src/train/eval/`).\n",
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
    if o.manner_weight != 0.0 {
        let _ = writeln!(
            md,
            "Training-free manner term (`inference::manner`) at weight {} in every row with a reference.\n",
            o.manner_weight
        );
    }
    if model.is_random_init() {
        let _ = writeln!(md, "**The model's weights are random-initialized.**\n");
    }
    md
}
