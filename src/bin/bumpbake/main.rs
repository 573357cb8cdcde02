//! The `bumpbake` command: parses arguments, runs one subcommand of the library, picks the exit code.
//!
//! Exit codes: 0 success, 1 a failed run (the message names the file and the problem), 2 a usage
//! error (from clap).

mod common;
mod height2normal;
mod preview;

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
    /// Render a lit, parallax-corrected preview of a texture set (colour + normal + height).
    Preview(Box<preview::Args>),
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
        Command::Preview(args) => preview::run(*args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("bumpbake: error: {}", common::error_chain(&err));
            ExitCode::from(1)
        }
    }
}
