//! Batch runs: many files through the commands, planned and checked as a whole, then run in
//! parallel on one pool.
//!
//! A front end (the `bumpbake` binary's many-input commands and its `batch` manifest) turns its
//! input into [`Task`]s: one command on named input and output files, with a canonical text of
//! its resolved options (the `key`). Everything else a batch needs is here, independent of what
//! the tasks compute:
//!
//! - [`paths`]: globs expanded in a stable order ([`expand_inputs`]), output names from patterns
//!   ([`OutputPattern`]: `{stem}`, `{name}`, `{ext}`, `{dir}`);
//! - [`plan`]: the checks made on the whole plan before any work ([`check_plan`]: every output
//!   inside the output root, also through symbolic links; no output written twice; no output
//!   that is an input), and the stable split into shards ([`Shard`]);
//! - [`state`]: what is up to date ([`State`]), from content hashes of inputs and outputs, the
//!   options and the bumpbake version, kept in a small JSON file in the output root;
//! - [`schedule`]: the run itself ([`run`]): `jobs` files at once on one pool of `threads`
//!   workers, so the threads of concurrent files never add up past the cores.
//!
//! Each task writes its outputs as the single-file command does (a temporary file renamed into
//! place), so an interrupted batch leaves every output complete or absent, and a rerun finishes
//! the rest. The outputs of a task depend only on its inputs and options, never on the number
//! of jobs or threads.

pub mod paths;
pub mod plan;
pub mod schedule;
pub mod state;

use std::path::PathBuf;

pub use paths::{
    absolute, expand_inputs, join, normalize, InputMatch, OutputPattern, DEFAULT_MAX_FILES,
};
pub use plan::{check_plan, Shard};
pub use schedule::{run, Event, Outcome, Schedule};
pub use state::{hash_file, hash_outputs, Freshness, State, STATE_FILE_PREFIX};

/// One command on named files: the unit a batch plans, checks, skips and runs.
#[derive(Clone, Debug)]
pub struct Task<W> {
    /// Where the task came from, for messages: `job 2 (height2normal)`, or the input's path.
    pub origin: String,
    /// The files it reads.
    pub inputs: Vec<PathBuf>,
    /// The files it writes (none for `check`).
    pub outputs: Vec<PathBuf>,
    /// The command and its resolved options as canonical text: two tasks with the same key and
    /// the same input bytes write the same output bytes.
    pub key: String,
    /// What the front end runs.
    pub work: W,
}
