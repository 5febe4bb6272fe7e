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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => {
            eprintln!("the authoring app is not built yet; see `flexmogen --help` for the commands that work");
            Ok(())
        }
        Some(Command::Inspect { file, json }) => cli::inspect(&file).map(|i| {
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&i).expect("serializable")
                );
            } else {
                print!("{}", cli::inspection_text(&i));
            }
        }),
        Some(Command::Convert { input, output }) => {
            cli::convert(&input, &output).map(|msg| eprintln!("{msg}"))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // IoError's message already starts with the file.
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
