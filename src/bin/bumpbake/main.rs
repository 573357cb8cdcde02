//! The `bumpbake` command: parses arguments, runs one subcommand of the library, picks the exit code.
//!
//! Exit codes: 0 success, 1 a failed run (the message names the file and the problem), 2 a usage
//! error (from clap).

mod common;
mod height2normal;
mod procedural;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Bakes textures for bump mapping: height maps to normal maps, normal-map codecs, procedural
/// patterns and parallax previews.
#[derive(Parser, Debug)]
#[command(name = "bumpbake", version, about, max_term_width = 100)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Compute a tangent-space normal map from a height map by finite differences.
    Height2normal(height2normal::Args),
    /// Write an analytic pattern's exact normal map (bumps, sine, domes, dimples, bricks, noise).
    Procedural(procedural::Args),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(err) => {
            // Help and version print to stdout with exit 0; usage errors exit 2.
            let _ = err.print();
            return ExitCode::from(err.exit_code().clamp(0, 255) as u8);
        }
    };
    let result = match cli.command {
        Command::Height2normal(args) => height2normal::run(args),
        Command::Procedural(args) => procedural::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("bumpbake: error: {}", common::error_chain(&err));
            ExitCode::from(1)
        }
    }
}
