//! The `bumpbake` command: parses arguments, runs one subcommand of the library, picks the exit code.
//!
//! Exit codes: 0 success, 1 a failed run (the message names the file and the problem), 2 a usage
//! error (clap's refusals, and every option value the library's `validate` refuses).

mod codec_cmds;
mod common;
mod height2normal;
mod preview;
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
    /// Float normals (OpenEXR) to a colour map, with round or best-fit quantization.
    Encode(codec_cmds::EncodeArgs),
    /// A colour map to unit float normals (OpenEXR): n = normalize(2c - 1).
    Decode(codec_cmds::DecodeArgs),
    /// A colour map to another: convention, x inversion, renormalisation, rgb/rg, 8/16 bits.
    Convert(codec_cmds::ConvertArgs),
    /// Validate a normal map and report; exit 1 when a --strict check fails.
    Check(codec_cmds::CheckArgs),
    /// Render a lit, parallax-corrected preview of a texture set (colour + normal + height).
    Preview(Box<preview::Args>),
}

/// 2 for a bad option value (a usage error, like clap's own refusals), 1 for a failed run.
fn exit_code(err: &anyhow::Error) -> u8 {
    let usage = err.chain().any(|cause| {
        matches!(
            cause.downcast_ref::<bumpbake::Error>(),
            Some(bumpbake::Error::InvalidValue { .. })
        )
    });
    if usage {
        2
    } else {
        1
    }
}

/// On SIGINT, SIGTERM or SIGHUP: remove the temporary outputs being written and exit with
/// 128 + the signal's usual number (130 for an interrupt), leaving the targets as they were.
fn remove_outputs_on_signal() {
    let installed = ctrlc::set_handler(|| {
        bumpbake::io::remove_pending_outputs_then(|_| std::process::exit(130))
    });
    if let Err(err) = installed {
        eprintln!("bumpbake: warning: cannot handle interrupts ({err}); an interrupted run may leave .bumpbake-*.tmp files");
    }
}

fn main() -> ExitCode {
    remove_outputs_on_signal();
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
        Command::Encode(args) => codec_cmds::encode(args),
        Command::Decode(args) => codec_cmds::decode(args),
        Command::Convert(args) => codec_cmds::convert(args),
        Command::Check(args) => codec_cmds::check(args),
        Command::Preview(args) => preview::run(*args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("bumpbake: error: {}", common::error_chain(&err));
            ExitCode::from(exit_code(&err))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bumpbake::commands::{
        ConvertOptions, DecodeOptions, EncodeOptions, Height2NormalOptions, PreviewOptions,
        ProceduralOptions, RunOptions,
    };
    use bumpbake::{CheckOptions, Pattern};

    fn parse(args: &[&str]) -> Command {
        let mut argv = vec!["bumpbake"];
        argv.extend_from_slice(args);
        Cli::try_parse_from(argv).expect("valid arguments").command
    }

    /// The flags' defaults are the library's: a command given no options builds exactly the
    /// library's `Default` options (so a manifest, which starts from the same `Default`, agrees).
    #[test]
    fn flag_defaults_are_the_library_defaults() {
        let Command::Height2normal(args) = parse(&["height2normal", "in.png", "-o", "out.png"])
        else {
            panic!("height2normal");
        };
        assert_eq!(args.options(), Height2NormalOptions::default());
        assert_eq!(args.run.options(), RunOptions::default());

        let Command::Preview(args) = parse(&["preview", "-o", "p.png"]) else {
            panic!("preview");
        };
        assert_eq!(args.options(), PreviewOptions::default());

        let Command::Encode(args) = parse(&["encode", "n.exr", "-o", "n.png"]) else {
            panic!("encode");
        };
        assert_eq!(args.options(), EncodeOptions::default());
        let Command::Decode(args) = parse(&["decode", "n.png", "-o", "n.exr"]) else {
            panic!("decode");
        };
        assert_eq!(args.options(), DecodeOptions::default());
        let Command::Convert(args) = parse(&["convert", "n.png", "-o", "m.png"]) else {
            panic!("convert");
        };
        assert_eq!(args.options(), ConvertOptions::default());
        let Command::Check(args) = parse(&["check", "n.png"]) else {
            panic!("check");
        };
        assert_eq!(args.options(), CheckOptions::default());

        // Every pattern: its parameters and the shared options.
        use bumpbake::procedural::{Bricks, Bumps, Domes, Noise, Sine};
        for (name, default) in [
            ("bumps", Pattern::Bumps(Bumps::default())),
            ("sine", Pattern::Sine(Sine::default())),
            ("domes", Pattern::Domes(Domes::default())),
            (
                "dimples",
                Pattern::Domes(Domes {
                    dimples: true,
                    ..Domes::default()
                }),
            ),
            ("bricks", Pattern::Bricks(Bricks::default())),
            ("noise", Pattern::Noise(Noise::default())),
        ] {
            let Command::Procedural(args) = parse(&["procedural", name, "-o", "p.png"]) else {
                panic!("procedural");
            };
            let (pattern, common) = args.pattern.split();
            assert_eq!(pattern, default, "{name}");
            assert_eq!(common.options(), ProceduralOptions::default(), "{name}");
        }
    }

    #[test]
    fn the_cli_is_well_formed() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
