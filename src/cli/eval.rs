//! `flexmogen eval`: DESIGN.md's evaluation protocol from the command line (`train::eval` does the work).

use flexmogen::inference::diffusion::Guidance;
use flexmogen::io::dataset::{Split, STYLES};
use flexmogen::train::eval::{EvalOptions, Sections};
use std::path::PathBuf;

/// `flexmogen eval --style-term`: which style direction the guidance adds (`Guidance::style_given_text`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum StyleTerm {
    /// w_s (G(c,s) − G(c,∅))
    GivenText,
    /// w_s (G(∅,s) − G(∅,∅)), the paper's
    Paper,
}

impl Default for StyleTerm {
    fn default() -> Self {
        if Guidance::RECOMMENDED.style_given_text {
            StyleTerm::GivenText
        } else {
            StyleTerm::Paper
        }
    }
}

/// `flexmogen eval --only`: one part of the report.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalOnly {
    /// The decoder alone: real clips through the VAE, judged as in the single-style tables.
    Vae,
    /// Manners the generator never trained on: SRA on the withheld styles (with --withheld-styles),
    /// manner retrieval of unseen references and the recovery of made manners.
    Unseen,
    /// The style-code probes: manner and action read from the style encoder's codes.
    Probes,
}

/// The evaluation's options (`flexmogen eval --help`).
#[derive(clap::Args)]
pub struct EvalArgs {
    #[arg(long)]
    pub model: PathBuf,
    #[arg(long)]
    pub data: PathBuf,
    /// classifiers.safetensors (from `train classifiers`); default MODEL/classifiers.safetensors.
    #[arg(long)]
    pub classifiers: Option<PathBuf>,
    /// Judges of both data sets' labels; default MODEL/classifiers_all.safetensors when it exists.
    /// Adds their SRA and content columns and judges dataset 1's new actions.
    #[arg(long)]
    pub classifiers_all: Option<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 8)]
    pub cases: usize,
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
    /// Only 200-frame sequences (quick check).
    #[arg(long)]
    pub quick: bool,
    /// Content guidance w_c of the generated rows.
    #[arg(long, default_value_t = flexmogen::inference::diffusion::Guidance::RECOMMENDED.w_content)]
    pub wc: f32,
    /// Style guidance w_s of the generated rows (the No-style row uses 0).
    #[arg(long, default_value_t = flexmogen::inference::diffusion::Guidance::RECOMMENDED.w_style)]
    pub ws: f32,
    /// Weight of the training-free manner term (`inference::manner`) in the rows with a reference
    /// (default: the app's).
    #[arg(long, default_value_t = flexmogen::inference::settings::DEFAULT_MANNER_WEIGHT)]
    pub wm: f32,
    /// Judge generated motion without the foot-contact cleanup the app applies.
    #[arg(long)]
    pub no_foot_lock: bool,
    /// The style term of the guidance: the style direction with the prompt present (default), or
    /// the paper's, without it.
    #[arg(long, value_enum, default_value_t = StyleTerm::default())]
    pub style_term: StyleTerm,
    /// Also write one CSV line per two-style sequence (measures and per-window margins).
    #[arg(long)]
    pub details: Option<PathBuf>,
    /// Judge cases drawn from the training split instead of the held-out ones (for choosing
    /// sampler settings such as --ws without looking at the held-out clips).
    #[arg(long)]
    pub tune: bool,
    /// Write only these sections: `vae` (the decoder alone: real clips through the VAE, no
    /// generation), `unseen` (the withheld styles, manner retrieval across and within actions,
    /// made-manner recovery) or `probes` (what the style codes carry).
    #[arg(long, value_enum)]
    pub only: Option<EvalOnly>,
    /// Styles withheld from a held-out-styles variant (comma-separated): report SRA on them.
    #[arg(long, value_delimiter = ',')]
    pub withheld_styles: Vec<String>,
}

/// Runs the evaluation and prints the report it writes.
pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let withheld_styles = a
        .withheld_styles
        .iter()
        .map(|w| {
            STYLES
                .iter()
                .position(|s| s == w)
                .ok_or_else(|| anyhow::anyhow!("--withheld-styles: unknown style '{w}'"))
        })
        .collect::<anyhow::Result<Vec<usize>>>()?;
    let o = EvalOptions {
        classifiers: a
            .classifiers
            .unwrap_or_else(|| a.model.join("classifiers.safetensors")),
        classifiers_all: a
            .classifiers_all
            .or_else(|| Some(a.model.join("classifiers_all.safetensors")).filter(|p| p.exists())),
        model: a.model,
        data: a.data,
        out: a.out,
        cases: a.cases,
        seeds: (0..a.seeds).collect(),
        steps: a.steps,
        single_lengths: if a.quick { vec![200] } else { vec![200, 400] },
        switch_lengths: if a.quick {
            vec![200]
        } else {
            vec![200, 400, 800]
        },
        guidance: Guidance {
            w_content: a.wc,
            w_style: a.ws,
            style_given_text: a.style_term == StyleTerm::GivenText,
        },
        manner_weight: a.wm,
        foot_lock: !a.no_foot_lock,
        details: a.details,
        withheld_styles,
        sections: match a.only {
            None => Sections::All,
            Some(EvalOnly::Vae) => Sections::Vae,
            Some(EvalOnly::Unseen) => Sections::Unseen,
            Some(EvalOnly::Probes) => Sections::Probes,
        },
        splits: if a.tune {
            vec![Split::Train]
        } else {
            vec![Split::HeldOutTake, Split::HeldOutPair]
        },
    };
    print!("{}", flexmogen::train::eval::run(&o)?);
    Ok(())
}
