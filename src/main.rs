//! `flexmogen`: the one binary. Subcommands stay thin; the work lives in the library.

use clap::{Parser, Subcommand};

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
enum Command {}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        None => {
            eprintln!("the authoring app is not built yet; see `flexmogen --help` for the commands that work");
            Ok(())
        }
        Some(c) => match c {},
    }
}
