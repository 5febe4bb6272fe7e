//! `flexmogen`: the one binary. Subcommands stay thin; the work lives in the library and `cli`.

mod cli;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "flexmogen",
    version,
    about = "FlexMoGen Studio: text- and style-driven motion authoring"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Joints, frames, fps and the mapping onto the model skeleton of a BVH file.
    Inspect {
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Retarget a BVH file onto the model skeleton (30 fps) and write .bvh, .glb or .gltf.
    Convert { input: PathBuf, output: PathBuf },
    /// Train one stage of the model (vae → style → t2m → sam; classifiers for evaluation).
    Train {
        stage: flexmogen::train::stages::Stage,
        /// The built training set (`flexmogen data build --out`).
        #[arg(long)]
        data: PathBuf,
        /// The run folder; each stage writes `OUT/<stage>/`, `sam` also `OUT/model/`.
        #[arg(long)]
        out: PathBuf,
        /// Wall-time budget.
        #[arg(long)]
        minutes: Option<f64>,
        #[arg(long, default_value_t = 20000)]
        steps: usize,
        #[arg(long, default_value_t = 16)]
        batch: usize,
        #[arg(long, default_value_t = 160)]
        max_frames: usize,
        #[arg(long, default_value_t = 5e-4)]
        lr: f64,
        /// Continue from OUT/<stage>/checkpoint.safetensors.
        #[arg(long)]
        resume: bool,
        /// `default` (DESIGN.md's CPU sizes) or `tiny` (tests).
        #[arg(long, default_value = "default")]
        config: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// DESIGN.md's evaluation protocol: writes a Markdown report.
    Eval {
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        data: PathBuf,
        /// classifiers.safetensors (from `train classifiers`); default MODEL/classifiers.safetensors.
        #[arg(long)]
        classifiers: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 8)]
        cases: usize,
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        #[arg(long, default_value_t = 20)]
        steps: usize,
        /// Only 200-frame sequences (quick check).
        #[arg(long)]
        quick: bool,
    },
    /// The training data set: check it, or build the training features.
    Data {
        #[command(subcommand)]
        command: DataCommand,
    },
}

#[derive(Subcommand)]
enum DataCommand {
    /// Read, feature-encode and decode every clip; report the worst round-trip errors and the time.
    Check {
        /// The unpacked data set (the folder of .bvh files or one above it).
        #[arg(long)]
        src: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Features of every clip and its mirror, normalization statistics, splits and captions.
    Build {
        #[arg(long)]
        src: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: anyhow::Result<()> = match cli.command {
        None => {
            eprintln!("the authoring app is not built yet; see `flexmogen --help` for the commands that work");
            Ok(())
        }
        Some(Command::Inspect { file, json }) => cli::inspect(&file).map_err(Into::into).map(|i| {
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&i).expect("serializable")
                );
            } else {
                print!("{}", cli::inspection_text(&i));
            }
        }),
        Some(Command::Convert { input, output }) => cli::convert(&input, &output)
            .map_err(Into::into)
            .map(|msg| eprintln!("{msg}")),
        Some(Command::Train {
            stage,
            data,
            out,
            minutes,
            steps,
            batch,
            max_frames,
            lr,
            resume,
            config,
            seed,
        }) => cli::train(cli::TrainArgs {
            stage,
            data,
            out,
            minutes,
            steps,
            batch,
            max_frames,
            lr,
            resume,
            config,
            seed,
        }),
        Some(Command::Eval {
            model,
            data,
            classifiers,
            out,
            cases,
            seeds,
            steps,
            quick,
        }) => {
            let o = flexmogen::train::eval::EvalOptions {
                classifiers: classifiers.unwrap_or_else(|| model.join("classifiers.safetensors")),
                model,
                data,
                out,
                cases,
                seeds: (0..seeds).collect(),
                steps,
                single_lengths: if quick { vec![200] } else { vec![200, 400] },
                switch_lengths: if quick {
                    vec![200]
                } else {
                    vec![200, 400, 800]
                },
            };
            flexmogen::train::eval::run(&o).map(|md| print!("{md}"))
        }
        Some(Command::Data { command }) => match command {
            DataCommand::Check { src, json } => cli::data_check(&src, json),
            DataCommand::Build { src, out } => cli::data_build(&src, &out),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // IoError's message already starts with the file.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
