//! The one engine behind every run of many files (`batch` manifests and many-input commands):
//! check the plan, pick the shard, skip what is up to date, run the rest in parallel with a
//! progress bar, then write the state file and the report.
//!
//! Exit codes: 2 when the plan is refused (before any work), 1 when any file failed or was
//! interrupted, 130 after Ctrl-C (the partial report and state are written first).

use std::collections::{BTreeMap, HashSet};
use std::convert::Infallible;
use std::ffi::OsString;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{bail, Result};
use bumpbake::batch::{self, Event, Freshness, Outcome, Schedule, Shard, State, Task};
use clap::ArgMatches;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Map, Value};

use crate::common::{error_chain, path_json, FileReport};
use crate::many::{EngineArgs, ProgressMode};
use crate::Command;

/// The most files in flight at once (`--jobs`): each is a thread waiting on the pool, and each
/// may hold a map in memory.
pub const MAX_JOBS: usize = bumpbake::commands::MAX_THREADS;

/// The version recorded in state files: outputs of another version are rebuilt.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Set while the engine runs files: Ctrl-C then stops starting new ones and writes the partial
/// report instead of exiting at once.
pub static RUNNING: AtomicBool = AtomicBool::new(false);
/// Set by the signal handler while [`RUNNING`].
pub static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Flags about how a run goes, not what it computes: the batch's own (a manifest may not set
/// them per job) and the many-input form's.
pub const RUN_FLAGS: &[&str] = &[
    "json",
    "threads",
    "out-dir",
    "suffix",
    "ext",
    "name",
    "jobs",
    "progress",
    "quiet",
    "report",
    "fail-fast",
    "help",
];
/// Options that name input files (preview's; a manifest gives them as named `inputs`).
pub const INPUT_PATH_OPTIONS: &[&str] = &["height", "normal", "color"];
/// Options that name output files (resolved against a manifest's folder, checked as outputs).
pub const OUTPUT_PATH_OPTIONS: &[&str] = &["output", "height-out", "sheet", "error-out"];

/// True for a flag that is an option of the computation: not a run flag, not a path. Only
/// those are a task's resolved options (and so its key).
/// Why `command` cannot write `output`, if it cannot: `mips` writes only GPU textures (.dds,
/// .ktx2), `normal2height` only images (.png, .tif/.tiff, .exr), `decode` only float normals
/// (.exr), the others images or textures; `preview` and `check` are not asked (their outputs
/// are pictures and reports). Checked before any work, so a wrong extension is a usage error.
pub fn unwritable_output(command: &Command, output: &std::path::Path) -> Option<String> {
    use bumpbake::io::{Container, OutputFormat};
    let texture = Container::from_path(output).is_some();
    let image = OutputFormat::from_path(output).ok();
    let name = output.display();
    match command {
        Command::Preview(_) | Command::Check(_) => None,
        Command::Mips(_) if !texture => Some(format!(
            "{name}: mips writes a texture with its levels: .dds or .ktx2"
        )),
        Command::Normal2height(_) if image.is_none() => Some(format!(
            "{name}: normal2height writes a height map: .png, .tif/.tiff or .exr"
        )),
        Command::Decode(_) if image != Some(OutputFormat::Exr) => {
            Some(format!("{name}: decode writes .exr only (float normals)"))
        }
        _ => not_image_or_texture(output),
    }
}

/// Why `output` is neither an image nor a GPU texture bumpbake writes, if it is not.
fn not_image_or_texture(output: &std::path::Path) -> Option<String> {
    let known = bumpbake::io::Container::from_path(output).is_some()
        || bumpbake::io::OutputFormat::from_path(output).is_ok();
    (!known).then(|| {
        format!(
            "{}: unsupported output format (use .png, .tif/.tiff, .exr, .dds or .ktx2)",
            output.display()
        )
    })
}

pub fn is_computation_option(long: &str) -> bool {
    !RUN_FLAGS.contains(&long)
        && !INPUT_PATH_OPTIONS.contains(&long)
        && !OUTPUT_PATH_OPTIONS.contains(&long)
}

/// Every option of one parsed command, defaults included, as `long-flag = value` (lists
/// comma-separated): what the report shows and the state's key hashes. Options with no value
/// (an unset optional flag) are left out. `command` is the subcommand (and pattern) whose
/// definitions `matches` came from.
pub fn resolved_options(command: &str, matches: &ArgMatches) -> BTreeMap<String, String> {
    let root = crate::cli_command();
    let mut definition = &root;
    for word in command.split(' ') {
        definition = definition
            .find_subcommand(word)
            .expect("a subcommand of the CLI");
    }
    let mut options = BTreeMap::new();
    for arg in definition.get_arguments() {
        let Some(long) = arg.get_long() else {
            continue;
        };
        if !is_computation_option(long) {
            continue;
        }
        if let Ok(Some(values)) = matches.try_get_raw(arg.get_id().as_str()) {
            let values: Vec<String> = values.map(|v| v.to_string_lossy().into_owned()).collect();
            options.insert(long.to_owned(), values.join(","));
        }
    }
    options
}

/// The canonical text a task's state key hashes: the command and its resolved options.
pub fn options_key(command: &str, options: &BTreeMap<String, String>) -> String {
    let mut key = command.to_owned();
    for (k, v) in options {
        key.push_str(&format!(" --{k}={v}"));
    }
    key
}

/// How the engine runs a plan.
pub struct EngineConfig {
    /// Outputs must stay inside this folder; the state file lives here.
    pub root: PathBuf,
    /// Allow outputs outside `root`.
    pub allow_outside: bool,
    /// Keep a state file and skip what is up to date.
    pub incremental: bool,
    /// Run everything, up to date or not.
    pub force: bool,
    /// Print the plan as JSON and run nothing.
    pub plan_only: bool,
    /// The part of the plan this process runs.
    pub shard: Shard,
    /// Jobs, threads, fail-fast.
    pub schedule: Schedule,
    /// Progress, quiet, report.
    pub engine: EngineArgs,
    /// Print the report on stdout.
    pub json: bool,
    /// What is being run (the manifest, or the command), for the report.
    pub source: OsString,
}

/// A failed file: the message, and what it reported before failing (a failed `check`).
pub struct Failure {
    message: String,
    report: Option<Box<FileReport>>,
}

impl From<String> for Failure {
    fn from(message: String) -> Failure {
        Failure {
            message,
            report: None,
        }
    }
}

/// A file that ran: its report, and with a state file the hashes of what it wrote.
pub struct Ran {
    report: FileReport,
    output_hashes: Option<std::result::Result<BTreeMap<String, String>, String>>,
}

/// What happens to each task of the shard.
enum Decision {
    Run(Option<batch::state::Record>, String),
    Skip(batch::state::Record, String),
    Broken(String),
}

enum Status {
    Done(FileReport, f64),
    Skipped(String),
    Failed(String, Option<FileReport>, f64),
    Interrupted,
    NotRun,
}

impl Status {
    fn name(&self) -> &'static str {
        match self {
            Status::Done(..) => "done",
            Status::Skipped(_) => "skipped",
            Status::Failed(..) => "failed",
            Status::Interrupted => "interrupted",
            Status::NotRun => "not-run",
        }
    }
}

/// Progress on stderr: a bar on a terminal, lines with `--progress always` elsewhere, nothing
/// otherwise.
struct Progress {
    bar: Option<ProgressBar>,
    lines: bool,
    done: u64,
    total: u64,
}

impl Progress {
    fn new(engine: &EngineArgs, total: u64) -> Progress {
        let terminal = std::io::stderr().is_terminal();
        let (bar, lines) = match (engine.quiet, engine.progress, terminal) {
            (true, _, _) | (_, ProgressMode::Never, _) => (false, false),
            (_, _, true) => (true, false),
            (_, ProgressMode::Always, false) => (false, true),
            (_, ProgressMode::Auto, false) => (false, false),
        };
        let bar = bar.then(|| {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} {bar:30} {pos}/{len} files  {per_sec}  ETA {eta}  {wide_msg}",
                )
                .expect("a valid template"),
            );
            bar
        });
        Progress {
            bar,
            lines,
            done: 0,
            total,
        }
    }

    fn started(&self, name: &str) {
        if let Some(bar) = &self.bar {
            bar.set_message(name.to_owned());
        }
    }

    fn finished(&mut self, name: &str, status: &str) {
        self.done += 1;
        if let Some(bar) = &self.bar {
            bar.inc(1);
        } else if self.lines {
            eprintln!("[{}/{}] {status}: {name}", self.done, self.total);
        }
    }

    /// A message on stderr that does not tear the bar.
    fn say(&self, message: &str) {
        match &self.bar {
            Some(bar) => bar.suspend(|| eprintln!("{message}")),
            None => eprintln!("{message}"),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

fn paths_json(paths: &[PathBuf]) -> Value {
    Value::Array(paths.iter().map(|p| path_json(p)).collect())
}

fn round3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// Refuses a `--report` path that would replace a file of the plan, the manifest or a state
/// file, or that cannot be written at all (a folder, a missing folder), before any work.
fn check_report_path(
    report: &std::path::Path,
    tasks: &[Task<Command>],
    config: &EngineConfig,
) -> Result<()> {
    let refuse = |why: String| -> Result<()> {
        Err(bumpbake::Error::Plan(format!("--report {}: {why}", report.display())).into())
    };
    let files = tasks.iter().flat_map(|t| t.inputs.iter().chain(&t.outputs));
    if let Some(path) = files.clone().find(|p| bumpbake::io::same_file(p, report)) {
        return refuse(format!("names {}, a file of the plan", path.display()));
    }
    if bumpbake::io::same_file(std::path::Path::new(&config.source), report) {
        return refuse("names the manifest".into());
    }
    let is_state = report
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with(batch::STATE_FILE_PREFIX));
    if is_state {
        return refuse(format!(
            "{}* names are kept for state files",
            batch::STATE_FILE_PREFIX
        ));
    }
    if report.is_dir() || report.file_name().is_none() {
        return refuse("is a folder, not a file".into());
    }
    if !bumpbake::io::output_dir(report).is_dir() {
        return refuse("its folder does not exist".into());
    }
    Ok(())
}

/// A checked plan and what the engine decided for each task of the shard: everything the ending
/// of a run (normal or interrupted) reports.
#[derive(Clone, Copy)]
struct Planned<'a> {
    tasks: &'a [Task<Command>],
    options: &'a [BTreeMap<String, String>],
    names: &'a [String],
    selected: &'a [usize],
    decisions: &'a [Decision],
    config: &'a EngineConfig,
    wall: Instant,
}

/// The ending of a run: each task's status from its decision and outcome, the state updated and
/// saved (after the outputs are on the disk), the report written and printed, the summary line.
/// Returns the report and the counts of failed and unfinished files.
fn finish(
    planned: &Planned,
    outcomes: Vec<Outcome<Ran, Failure>>,
    state: &mut Option<State>,
    interrupted: bool,
) -> Result<(Value, usize, usize)> {
    let Planned {
        tasks,
        options,
        names,
        selected,
        decisions,
        config,
        wall,
    } = *planned;
    let mut outcomes = outcomes.into_iter();
    let mut statuses = Vec::with_capacity(selected.len());
    let mut hashes_of: std::collections::HashMap<usize, BTreeMap<String, String>> =
        std::collections::HashMap::new();
    for (&i, decision) in selected.iter().zip(decisions) {
        let status = match decision {
            Decision::Skip(_, why) => Status::Skipped(why.clone()),
            Decision::Broken(why) => Status::Failed(why.clone(), None, 0.0),
            Decision::Run(..) => match outcomes.next().unwrap_or(Outcome::NotRun) {
                Outcome::Done { result, ms } => {
                    match (&result.report.failure, result.output_hashes) {
                        (Some(f), _) => Status::Failed(f.clone(), Some(result.report), ms),
                        (None, Some(Err(e))) => Status::Failed(e, Some(result.report), ms),
                        (None, hashes) => {
                            hashes_of.insert(i, hashes.and_then(|h| h.ok()).unwrap_or_default());
                            Status::Done(result.report, ms)
                        }
                    }
                }
                Outcome::Failed { error, ms } => {
                    Status::Failed(error.message, error.report.map(|r| *r), ms)
                }
                Outcome::Interrupted => Status::Interrupted,
                Outcome::NotRun => Status::NotRun,
            },
        };
        if let Some(state) = state.as_mut() {
            match (&status, decision) {
                (Status::Done(..), Decision::Run(Some(fp), _)) => {
                    let hashes = hashes_of.remove(&i).unwrap_or_default();
                    state.record(&names[i], fp.clone(), hashes);
                }
                (Status::Skipped(_), Decision::Skip(fp, _)) => state.keep(&names[i], fp),
                (Status::Failed(..), _) => state.forget(&names[i]),
                _ => {}
            }
        }
        statuses.push(status);
    }
    if let Some(state) = state.as_ref() {
        // Outputs reach the disk before the state that calls them up to date does.
        let saved = bumpbake::io::sync_deferred()
            .and_then(|()| state.save())
            .and_then(|()| bumpbake::io::sync_deferred());
        if let Err(e) = saved {
            eprintln!("bumpbake: warning: state file not written: {e}");
        }
    }
    let count = |name: &str| statuses.iter().filter(|s| s.name() == name).count();
    let (done, skipped, failed) = (count("done"), count("skipped"), count("failed"));
    let unfinished = count("interrupted") + count("not-run");
    let seconds = wall.elapsed().as_secs_f64();
    let files: Vec<Value> = selected
        .iter()
        .zip(&statuses)
        .zip(decisions)
        .map(|((&i, status), decision)| {
            let task = &tasks[i];
            let mut f = Map::new();
            f.insert("origin".into(), json!(task.origin));
            f.insert("command".into(), json!(task.work.name()));
            f.insert("inputs".into(), paths_json(&task.inputs));
            f.insert("outputs".into(), paths_json(&task.outputs));
            f.insert("options".into(), json!(options[i]));
            f.insert("status".into(), json!(status.name()));
            if let (Decision::Run(_, why), false) = (decision, matches!(status, Status::Skipped(_)))
            {
                if !why.is_empty() {
                    f.insert("reason".into(), json!(why));
                }
            }
            let (report, ms) = match status {
                Status::Done(r, ms) => (Some(r), Some(*ms)),
                Status::Failed(error, r, ms) => {
                    f.insert("error".into(), json!(error));
                    (r.as_ref(), Some(*ms))
                }
                Status::Skipped(why) => {
                    f.insert("reason".into(), json!(why));
                    (None, None)
                }
                _ => (None, None),
            };
            if let Some(ms) = ms {
                f.insert("time_ms".into(), json!(round3(ms)));
            }
            if let Some(report) = report {
                f.insert("report".into(), Value::Object(report.fields.clone()));
                if !report.warnings.is_empty() {
                    f.insert("warnings".into(), json!(report.warnings));
                }
            }
            Value::Object(f)
        })
        .collect();
    let document = json!({
        "source": config.source.to_string_lossy(),
        "shard": config.shard.to_string(),
        "files": files,
        "summary": {
            "tasks_in_plan": tasks.len(),
            "total": selected.len(),
            "done": done,
            "skipped": skipped,
            "failed": failed,
            "interrupted": count("interrupted"),
            "not_run": count("not-run"),
            "wall_ms": round3(seconds * 1e3),
            "files_per_second": if seconds > 0.0 { round3((done as f64) / seconds) } else { 0.0 },
            "jobs": config.schedule.concurrent_files(),
            "threads": config.schedule.worker_threads(),
            "state_file": state.as_ref().map(|s| path_json(s.path())),
        },
    });
    if let Some(path) = &config.engine.report {
        let text = serde_json::to_vec_pretty(&document)?;
        bumpbake::io::write_atomically(path, |w| {
            w.write_all(&text).map_err(|source| bumpbake::Error::Io {
                path: path.clone(),
                source,
            })
        })?;
        bumpbake::io::sync_deferred()?;
    }
    if config.json {
        crate::common::print_out(format_args!("{document}\n"))?;
    } else {
        // A check's report per file, in plan order; with --quiet, only check's (its report is
        // what it produces; the others' are notes on a file written).
        for (status, &k) in statuses.iter().zip(selected) {
            let note = !matches!(tasks[k].work, Command::Check(_));
            if note && config.engine.quiet {
                continue;
            }
            if let Status::Done(r, _) | Status::Failed(_, Some(r), _) = status {
                if let Some(text) = &r.text {
                    crate::common::print_out(format_args!("{text}"))?;
                }
            }
        }
    }
    if !config.engine.quiet {
        eprintln!(
            "bumpbake: {} file(s){}: {done} done, {skipped} skipped, {failed} failed{} in {seconds:.2} s ({:.1} files/s)",
            selected.len(),
            if config.shard == Shard::ALL { String::new() } else { format!(" in shard {}", config.shard) },
            if unfinished > 0 { format!(", {unfinished} not finished") } else { String::new() },
            done as f64 / seconds.max(1e-9),
        );
        if interrupted {
            eprintln!("bumpbake: interrupted; a rerun finishes the rest");
        }
    }
    Ok((document, failed, unfinished))
}

/// Runs `tasks` (with their resolved `options`, for the report) as `config` says.
pub fn run(
    tasks: Vec<Task<Command>>,
    options: Vec<BTreeMap<String, String>>,
    config: &EngineConfig,
) -> Result<()> {
    let wall = Instant::now();
    // Refused before anything starts: a mistyped count would start that many threads.
    bumpbake::commands::RunOptions {
        threads: config.schedule.threads,
        ..Default::default()
    }
    .validate()?;
    if config.schedule.jobs > MAX_JOBS {
        return Err(bumpbake::Error::invalid_value(
            "jobs",
            format!(
                "must be 0 (two per worker thread) to {MAX_JOBS}, got {}",
                config.schedule.jobs
            ),
        )
        .into());
    }
    batch::check_plan(&tasks, &config.root, config.allow_outside)?;
    if let Some(report) = &config.engine.report {
        check_report_path(report, &tasks, config)?;
    }
    // An output format the command does not write fails every file: say so before any work.
    for task in &tasks {
        // The first output is the command's own; the others (procedural's `height-out`) are
        // images or textures.
        for (k, output) in task.outputs.iter().enumerate() {
            let why = match k {
                0 => unwritable_output(&task.work, output),
                _ => not_image_or_texture(output),
            };
            if let Some(why) = why {
                return Err(bumpbake::Error::Plan(format!("{}: {why}", task.origin)).into());
            }
        }
    }
    let names: Vec<String> = tasks
        .iter()
        .map(|t| Shard::task_name(t, &config.root))
        .collect();
    let selected: Vec<usize> = (0..tasks.len())
        .filter(|&i| config.shard.selects(&names[i]))
        .collect();

    let mut state = config
        .incremental
        .then(|| State::load(&config.root, config.shard));
    if let Some(state) = &state {
        for warning in &state.warnings {
            eprintln!("bumpbake: warning: state file {warning}");
        }
    }
    // Hashing inputs (and, for the freshness test, outputs) is the plan's only real work: spread
    // it over the cores.
    let decisions: Vec<Decision> = selected
        .par_iter()
        .map(|&i| {
            let task = &tasks[i];
            let Some(state) = &state else {
                return Decision::Run(None, String::new());
            };
            match state.fingerprint(task, VERSION) {
                Err(e) => Decision::Broken(e.to_string()),
                Ok(fingerprint) => {
                    let freshness = if config.force {
                        Freshness::Stale("--force".into())
                    } else {
                        state.freshness(&names[i], task, &fingerprint)
                    };
                    match freshness {
                        Freshness::UpToDate => Decision::Skip(
                            fingerprint,
                            "up to date: inputs, options and bumpbake version unchanged since \
                             the outputs were written"
                                .into(),
                        ),
                        Freshness::Stale(why) => Decision::Run(Some(fingerprint), why),
                    }
                }
            }
        })
        .collect();

    if config.plan_only {
        let plan: Vec<Value> = selected
            .iter()
            .zip(&decisions)
            .map(|(&i, decision)| {
                let task = &tasks[i];
                let (action, reason, hashes) = match decision {
                    Decision::Run(fp, why) => {
                        ("run", why.clone(), fp.as_ref().map(|f| json!(f.inputs)))
                    }
                    Decision::Skip(fp, why) => ("skip", why.clone(), Some(json!(fp.inputs))),
                    Decision::Broken(why) => ("fail", why.clone(), None),
                };
                json!({
                    "origin": task.origin,
                    "command": task.work.name(),
                    "inputs": paths_json(&task.inputs),
                    "outputs": paths_json(&task.outputs),
                    "options": options[i],
                    "shard_key": names[i],
                    "input_hashes": hashes,
                    "action": action,
                    "reason": reason,
                })
            })
            .collect();
        let document = json!({
            "source": config.source.to_string_lossy(),
            "shard": config.shard.to_string(),
            "tasks_in_plan": tasks.len(),
            "tasks_in_shard": selected.len(),
            "plan": plan,
        });
        let text = serde_json::to_string_pretty(&document)?;
        crate::common::print_out(format_args!("{text}\n"))?;
        return Ok(());
    }

    // Output folders exist before any file runs; temporary files of killed runs are cleared.
    let mut folders = HashSet::new();
    for &i in &selected {
        for output in &tasks[i].outputs {
            folders.insert(bumpbake::io::output_dir(output));
        }
    }
    if config.incremental {
        // The state file lives in the root.
        folders.insert(config.root.clone());
    }
    let mut folders: Vec<PathBuf> = folders.into_iter().collect();
    folders.sort();
    for folder in &folders {
        std::fs::create_dir_all(folder)
            .map_err(|e| anyhow::anyhow!("{}: cannot create the folder: {e}", folder.display()))?;
        for stale in bumpbake::io::remove_stale_temporaries(folder) {
            eprintln!(
                "bumpbake: removed {}, left by a run that was killed",
                stale.display()
            );
        }
    }

    // The tasks that run, in plan order; `runs[k]` is the index in `tasks` of the k-th.
    let runs: Vec<usize> = selected
        .iter()
        .zip(&decisions)
        .filter(|(_, d)| matches!(d, Decision::Run(..)))
        .map(|(&i, _)| i)
        .collect();
    let to_run: Vec<Task<&Command>> = runs
        .iter()
        .map(|&i| Task {
            origin: tasks[i].origin.clone(),
            inputs: tasks[i].inputs.clone(),
            outputs: tasks[i].outputs.clone(),
            key: String::new(),
            work: &tasks[i].work,
        })
        .collect();

    let planned = Planned {
        tasks: &tasks,
        options: &options,
        names: &names,
        selected: &selected,
        decisions: &decisions,
        config,
        wall,
    };

    if config.incremental {
        // One flush for the whole batch instead of one per output (bumpbake::io::defer_syncs):
        // what the state records is on the disk first, so a power cut costs a rerun, not data.
        bumpbake::io::defer_syncs();
    }
    let origins: Vec<&str> = runs.iter().map(|&i| tasks[i].origin.as_str()).collect();
    let mut progress = Progress::new(&config.engine, to_run.len() as u64);
    INTERRUPTED.store(false, Ordering::SeqCst);
    RUNNING.store(true, Ordering::SeqCst);
    // The state is used by whichever ending runs: the interrupt (which exits) or the normal one.
    let state_cell = std::cell::RefCell::new(state.take());
    let outcomes = batch::run(
        &to_run,
        &config.schedule,
        &INTERRUPTED,
        |event: Event<Ran, Failure>| match event {
            Event::Started { index } => progress.started(origins[index]),
            Event::Finished { index, outcome } => {
                let status = match outcome {
                    Outcome::Done { result, .. } if result.report.failure.is_none() => "done",
                    _ => "failed",
                };
                match outcome {
                    Outcome::Failed { error, .. } => {
                        progress.say(&format!("bumpbake: error: {}", error.message))
                    }
                    Outcome::Done { result, .. } => {
                        if !config.engine.quiet {
                            for n in &result.report.notes {
                                progress.say(&format!("bumpbake: {n}"));
                            }
                        }
                        for w in &result.report.warnings {
                            progress.say(&format!("bumpbake: warning: {w}"));
                        }
                        if let Some(f) = &result.report.failure {
                            progress.say(&format!("bumpbake: error: {f}"));
                        }
                    }
                    _ => {}
                }
                progress.finished(origins[index], status);
            }
        },
        |partial| -> Infallible {
            let mut state = state_cell.borrow_mut();
            if let Err(e) = finish(&planned, partial, &mut state, true) {
                eprintln!("bumpbake: error: {}", error_chain(&e));
            }
            bumpbake::io::remove_pending_outputs_then(|_| std::process::exit(130))
        },
        |task| {
            let report = crate::execute(task.work, true).map_err(|e| Failure {
                message: error_chain(&e),
                report: None,
            })?;
            let output_hashes = config
                .incremental
                .then(|| batch::hash_outputs(task, &config.root).map_err(|e| e.to_string()));
            Ok(Ran {
                report,
                output_hashes,
            })
        },
    )?;
    RUNNING.store(false, Ordering::SeqCst);
    progress.finish();
    let mut state = state_cell.into_inner();
    // A signal after the last file finished, before the engine stopped listening, still ends
    // the run as an interruption: the report and state are complete, the exit code says 130.
    let interrupted = INTERRUPTED.load(Ordering::SeqCst);
    let (_, failed, unfinished) = finish(&planned, outcomes, &mut state, interrupted)?;
    if interrupted {
        bumpbake::io::remove_pending_outputs_then(|_| std::process::exit(130));
    }
    if failed + unfinished > 0 {
        // Files not run (after a failure under --fail-fast) are counted apart from failures.
        bail!(
            "{failed} of {} file(s) failed{}{}",
            selected.len(),
            if unfinished > 0 {
                format!(", {unfinished} not run")
            } else {
                String::new()
            },
            match &config.engine.report {
                Some(path) => format!(" (see {})", path.display()),
                None => String::new(),
            }
        );
    }
    Ok(())
}
