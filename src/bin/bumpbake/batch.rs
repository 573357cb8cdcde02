//! `bumpbake batch MANIFEST.toml`: every job of a manifest through the engine.

use std::path::PathBuf;

use bumpbake::batch::{Schedule, Shard, DEFAULT_MAX_FILES};
use clap::Args as ClapArgs;

use crate::engine::{self, EngineConfig};
use crate::manifest;
use crate::many::EngineArgs;

#[derive(ClapArgs, Debug, Clone)]
pub struct Args {
    /// The manifest (TOML): a [defaults] table and [[job]] tables (see docs/batch.md).
    pub manifest: PathBuf,
    /// Worker threads shared by all files (0 = one per core). Outputs are identical for every
    /// count.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Print the report (per file and a summary) as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Run every file, even those whose outputs are up to date.
    #[arg(long)]
    pub force: bool,
    /// Run part K of N of the plan (by a hash of each output's name): N processes or machines
    /// running 1/N .. N/N together run the whole plan, each file once.
    #[arg(long, value_name = "K/N", default_value_t = Shard::ALL)]
    pub shard: Shard,
    /// Print the resolved plan (inputs, outputs, options, hashes, what would be skipped) as
    /// JSON and run nothing.
    #[arg(long)]
    pub plan: bool,
    /// Outputs must stay inside this folder (default: the manifest's folder); the state file
    /// .bumpbake-state.json is kept here.
    #[arg(long, value_name = "DIR")]
    pub out_root: Option<PathBuf>,
    /// Allow outputs outside the output root (absolute patterns, `..`, links leading out).
    #[arg(long)]
    pub allow_outside: bool,
    /// Refuse a job whose inputs match more files than this.
    #[arg(long, default_value_t = DEFAULT_MAX_FILES)]
    pub max_files: usize,
    #[command(flatten)]
    pub engine: EngineArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let loaded = manifest::load(&args.manifest, args.max_files, args.allow_outside)?;
    let root = match &args.out_root {
        Some(dir) => dir.clone(),
        None => bumpbake::io::output_dir(&args.manifest),
    };
    let config = EngineConfig {
        root,
        allow_outside: args.allow_outside,
        incremental: true,
        force: args.force,
        plan_only: args.plan,
        shard: args.shard,
        schedule: Schedule {
            jobs: args.engine.jobs,
            threads: args.threads,
            fail_fast: args.engine.fail_fast,
        },
        engine: args.engine.clone(),
        json: args.json,
        source: args.manifest.clone().into_os_string(),
    };
    engine::run(loaded.tasks, loaded.options, &config)
}
