//! What is up to date: content hashes kept in a small state file in the output root.
//!
//! A task is skipped when a record shows its outputs were written from inputs with the same
//! content, the same options and the same bumpbake version, and each output still has the
//! content then written. Content hashes (BLAKE3), not timestamps: a fresh CI checkout gives
//! every file a new time and the same bytes.
//!
//! The file is `.bumpbake-state.json` in the output root (`.bumpbake-state.shard-K-of-N.json`
//! for a shard, so shards running at once in one folder never write one file). Every such file
//! in the root is read, so a run sees what any shard recorded; a record from an older run can
//! never cause a wrong skip, since it matches only when every hash does. The file is written
//! atomically at the end of a run, and also when a run is interrupted.

use std::collections::BTreeMap;
use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::paths::portable_name;
use super::plan::Shard;
use super::Task;
use crate::error::{Error, Result};

/// Every state file's name starts with this and ends with `.json`.
pub const STATE_FILE_PREFIX: &str = ".bumpbake-state";

/// State files larger than this are ignored (with a warning) rather than read into memory.
const MAX_STATE_BYTES: u64 = 256 << 20;

/// The BLAKE3 hash of a file's content, in hex.
pub fn hash_file(path: &Path) -> Result<String> {
    let io_err = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = fs::File::open(path).map_err(io_err)?;
    let mut hasher = blake3::Hasher::new();
    std::io::copy(&mut file, &mut hasher).map_err(io_err)?;
    Ok(hasher.finalize().to_hex().to_string())
}

/// The content hashes of `task`'s outputs by recorded name (relative to `root`): what
/// [`State::record`] keeps. Needs no state, so the worker that just wrote the files hashes them
/// while they are in the page cache.
pub fn hash_outputs<W>(task: &Task<W>, root: &Path) -> Result<BTreeMap<String, String>> {
    task.outputs
        .iter()
        .map(|output| Ok((portable_name(output, root), hash_file(output)?)))
        .collect()
}

/// What one task's outputs were made from, and what they were.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Record {
    /// The bumpbake version that wrote them.
    pub version: String,
    /// The BLAKE3 hash of the task's key (command and resolved options).
    pub options: String,
    /// Input name (its path relative to the output root, `/`-separated) to content hash.
    pub inputs: BTreeMap<String, String>,
    /// Output name to content hash.
    pub outputs: BTreeMap<String, String>,
}

impl Record {
    fn to_json(&self) -> Value {
        json!({
            "version": self.version,
            "options": self.options,
            "inputs": self.inputs,
            "outputs": self.outputs,
        })
    }

    fn from_json(value: &Value) -> Option<Record> {
        let map = |key: &str| -> Option<BTreeMap<String, String>> {
            value
                .get(key)?
                .as_object()?
                .iter()
                .map(|(k, v)| Some((k.clone(), v.as_str()?.to_owned())))
                .collect()
        };
        Some(Record {
            version: value.get("version")?.as_str()?.to_owned(),
            options: value.get("options")?.as_str()?.to_owned(),
            inputs: map("inputs")?,
            outputs: map("outputs")?,
        })
    }
}

/// Whether a task needs to run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Freshness {
    /// Its outputs are what it would write: inputs, options and version unchanged since.
    UpToDate,
    /// It must run, and why (`never built`, `options changed`, `input a.png changed`, ...).
    Stale(String),
}

/// The records of one output root.
#[derive(Debug)]
pub struct State {
    root: PathBuf,
    own_path: PathBuf,
    /// Every record read, by task name, from every state file in the root (own file first).
    known: BTreeMap<String, Vec<Record>>,
    /// What this run's own file will hold.
    own: BTreeMap<String, Record>,
    /// State files that could not be read, and why; they are ignored.
    pub warnings: Vec<String>,
}

impl State {
    /// The state file this run writes: `.bumpbake-state.json`, or one per shard.
    pub fn file_name(shard: Shard) -> String {
        if shard == Shard::ALL {
            format!("{STATE_FILE_PREFIX}.json")
        } else {
            format!(
                "{STATE_FILE_PREFIX}.shard-{}-of-{}.json",
                shard.index, shard.count
            )
        }
    }

    /// Reads every state file in `root`. Unreadable or malformed files are ignored and named in
    /// [`State::warnings`]: at worst a task runs again.
    pub fn load(root: &Path, shard: Shard) -> State {
        let own_path = root.join(State::file_name(shard));
        let mut state = State {
            root: root.to_owned(),
            own_path: own_path.clone(),
            known: BTreeMap::new(),
            own: BTreeMap::new(),
            warnings: Vec::new(),
        };
        let mut files: Vec<PathBuf> = match fs::read_dir(root) {
            Ok(entries) => entries
                .filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with(STATE_FILE_PREFIX) && n.ends_with(".json"))
                })
                .collect(),
            Err(_) => Vec::new(),
        };
        // The own file first, then the others in name order: a stable order of candidates.
        files.sort_by_key(|p| (*p != own_path, p.clone()));
        for path in files {
            match read_records(&path) {
                Ok(records) => {
                    for (name, record) in records {
                        if path == own_path {
                            state.own.insert(name.clone(), record.clone());
                        }
                        state.known.entry(name).or_default().push(record);
                    }
                }
                Err(why) => state
                    .warnings
                    .push(format!("{}: ignored ({why})", path.display())),
            }
        }
        state
    }

    /// The record a task would leave if it ran now, apart from its outputs' hashes: hashes of
    /// its inputs and key, and `version`.
    pub fn fingerprint<W>(&self, task: &Task<W>, version: &str) -> Result<Record> {
        let mut inputs = BTreeMap::new();
        for input in &task.inputs {
            inputs.insert(portable_name(input, &self.root), hash_file(input)?);
        }
        Ok(Record {
            version: version.to_owned(),
            options: blake3::hash(task.key.as_bytes()).to_hex().to_string(),
            inputs,
            outputs: BTreeMap::new(),
        })
    }

    /// Whether the task named `name` must run, given its `fingerprint` ([`State::fingerprint`]).
    /// Reads (hashes) its existing outputs.
    pub fn freshness<W>(&self, name: &str, task: &Task<W>, fingerprint: &Record) -> Freshness {
        if task.outputs.is_empty() {
            return Freshness::Stale("writes no output (checks always run)".into());
        }
        let Some(records) = self.known.get(name) else {
            return Freshness::Stale("never built".into());
        };
        let mut reason = None;
        for record in records {
            let why = if record.version != fingerprint.version {
                Some(format!(
                    "bumpbake version changed ({} -> {})",
                    record.version, fingerprint.version
                ))
            } else if record.options != fingerprint.options {
                Some("options changed".to_string())
            } else if record.inputs != fingerprint.inputs {
                let changed = fingerprint
                    .inputs
                    .iter()
                    .find(|(k, v)| record.inputs.get(*k) != Some(v))
                    .map(|(k, _)| k.clone())
                    .unwrap_or_default();
                Some(format!("input {changed} changed"))
            } else {
                self.outputs_changed(task, record)
            };
            match why {
                None => return Freshness::UpToDate,
                Some(why) => {
                    reason.get_or_insert(why);
                }
            }
        }
        Freshness::Stale(reason.unwrap_or_else(|| "never built".into()))
    }

    /// Why the outputs on disk are not the recorded ones, if they are not.
    fn outputs_changed<W>(&self, task: &Task<W>, record: &Record) -> Option<String> {
        for output in &task.outputs {
            let name = portable_name(output, &self.root);
            let Some(expected) = record.outputs.get(&name) else {
                return Some(format!("output {name} is new"));
            };
            match hash_file(output) {
                Ok(hash) if hash == *expected => {}
                Ok(_) => return Some(format!("output {name} was modified")),
                Err(_) => return Some(format!("output {name} is missing")),
            }
        }
        None
    }

    /// Records that the task named `name` wrote outputs with the content hashes `outputs`
    /// ([`hash_outputs`]) from `fingerprint`.
    pub fn record(
        &mut self,
        name: &str,
        mut fingerprint: Record,
        outputs: BTreeMap<String, String>,
    ) {
        fingerprint.outputs = outputs;
        self.own.insert(name.to_owned(), fingerprint);
    }

    /// Keeps a skipped task's matching record in this run's own file.
    pub fn keep(&mut self, name: &str, fingerprint: &Record) {
        if let Some(record) = self.known.get(name).and_then(|records| {
            records.iter().find(|r| {
                r.version == fingerprint.version
                    && r.options == fingerprint.options
                    && r.inputs == fingerprint.inputs
            })
        }) {
            self.own.insert(name.to_owned(), record.clone());
        }
    }

    /// Drops the record of the task named `name` (it failed: its old outputs are stale).
    pub fn forget(&mut self, name: &str) {
        self.own.remove(name);
    }

    /// The path of this run's own state file.
    pub fn path(&self) -> &Path {
        &self.own_path
    }

    /// Writes this run's own state file atomically.
    pub fn save(&self) -> Result<()> {
        let tasks: serde_json::Map<String, Value> = self
            .own
            .iter()
            .map(|(name, record)| (name.clone(), record.to_json()))
            .collect();
        let text = serde_json::to_vec_pretty(&json!({"format": 1, "tasks": tasks}))
            .expect("JSON of strings");
        crate::io::write_atomically(&self.own_path, |w| {
            w.write_all(&text).map_err(|source| Error::Io {
                path: self.own_path.clone(),
                source,
            })
        })
    }
}

fn read_records(path: &Path) -> std::result::Result<Vec<(String, Record)>, String> {
    let meta = fs::metadata(path).map_err(|e| e.to_string())?;
    // A FIFO or a device (a link to /dev/zero) has no length to check and would hang or grow.
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    let mut text = Vec::new();
    fs::File::open(path)
        .and_then(|f| f.take(MAX_STATE_BYTES + 1).read_to_end(&mut text))
        .map_err(|e| e.to_string())?;
    if text.len() as u64 > MAX_STATE_BYTES {
        return Err(format!("larger than {} MiB", MAX_STATE_BYTES >> 20));
    }
    let value: Value = serde_json::from_slice(&text).map_err(|e| e.to_string())?;
    if value.get("format").and_then(Value::as_u64) != Some(1) {
        return Err("not a format-1 bumpbake state file".into());
    }
    let tasks = value
        .get("tasks")
        .and_then(Value::as_object)
        .ok_or("no `tasks` object")?;
    Ok(tasks
        .iter()
        .filter_map(|(name, v)| Some((name.clone(), Record::from_json(v)?)))
        .collect())
}
