//! For a shell: completion scripts (clap_complete) and man pages (clap_mangen), both made from
//! the same command-line definition as the parser, so they never drift from it.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

#[derive(Args, Debug, Clone)]
pub struct CompletionArgs {
    /// The shell.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

#[derive(Args, Debug, Clone)]
pub struct ManArgs {
    /// Folder to write bumpbake.1 and one bumpbake-COMMAND.1 per command into (created if missing).
    #[arg(long, default_value = "man")]
    pub out_dir: PathBuf,
}

/// Prints the completion script on stdout (e.g. `bumpbake completions bash > /etc/bash_completion.d/bumpbake`).
pub fn completions(args: CompletionArgs) -> anyhow::Result<()> {
    let mut command = crate::cli_command();
    let mut script = Vec::new();
    clap_complete::generate(args.shell, &mut command, "bumpbake", &mut script);
    std::io::stdout().write_all(&script)?;
    Ok(())
}

/// Writes the man pages, each atomically.
pub fn man(args: ManArgs) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out_dir)
        .with_context(|| format!("{}: cannot create the folder", args.out_dir.display()))?;
    let mut command = crate::cli_command();
    command.build();
    let mut pages = vec![("bumpbake".to_owned(), command.clone())];
    // clap's own `help` subcommand has nothing a page would add.
    for sub in command.get_subcommands().filter(|c| c.get_name() != "help") {
        let name = format!("bumpbake-{}", sub.get_name());
        pages.push((name.clone(), sub.clone().display_name(name.clone())));
        for pattern in sub.get_subcommands().filter(|c| c.get_name() != "help") {
            let name = format!("{name}-{}", pattern.get_name());
            pages.push((name.clone(), pattern.clone().display_name(name)));
        }
    }
    for (name, page) in pages {
        let mut roff = Vec::new();
        clap_mangen::Man::new(page).render(&mut roff)?;
        let path = args.out_dir.join(format!("{name}.1"));
        bumpbake::io::write_atomically(&path, |w| {
            w.write_all(&roff).map_err(|source| bumpbake::Error::Io {
                path: path.clone(),
                source,
            })
        })?;
        // The list of pages is informational: a closed pipe (`| head`) is not an error.
        let _ = writeln!(std::io::stdout(), "{}", path.display());
    }
    Ok(())
}
