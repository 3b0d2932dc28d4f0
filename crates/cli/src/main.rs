//! `grainbreak`: the command-line front end. Argument parsing and printing only; every
//! computation lives in the library crates.

mod cmd;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "grainbreak", version, about = "Micro-CT sand grains: reconstruct, measure, crush, analyse")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    // Each variant: one subcommand, implemented in cmd/<name>.rs as `Args` + `run`.
}

fn main() {
    let cli = Cli::parse();
    let result: anyhow::Result<()> = match cli.command {};
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
