//! Filesystem safety, in one place: outputs written to a temporary file beside the target and
//! renamed when complete, sets of outputs written all or none, and the one answer to "do these
//! two paths name the same file?".

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use super::cleanup::Pending;
use crate::error::{Error, Result};

/// Where `path` points: the file itself resolved when it exists (links, `.` and `..` followed),
/// else its directory resolved and joined with its name. `None` when neither resolves (the
/// directory does not exist, or the path has no file name).
fn resolved(path: &Path) -> Option<PathBuf> {
    if let Ok(p) = fs::canonicalize(path) {
        return Some(p);
    }
    let name = path.file_name()?;
    Some(fs::canonicalize(output_dir(path)).ok()?.join(name))
}

/// True when `a` and `b` name the same file: the same resolved path (also before either
/// exists, through links, `.` and `..`), or, for existing files, the same device and inode
/// (hard links). The one answer every command uses for inputs against outputs and outputs
/// against each other.
pub fn same_file(a: &Path, b: &Path) -> bool {
    let same_path = match (resolved(a), resolved(b)) {
        (Some(x), Some(y)) => x == y,
        _ => false,
    };
    #[cfg(unix)]
    let same_path = same_path || {
        use std::os::unix::fs::MetadataExt;
        match (fs::metadata(a), fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    };
    same_path
}

/// Fails when `output` names the same file as `input` ([`same_file`]).
pub fn ensure_distinct(input: &Path, output: &Path) -> Result<()> {
    if same_file(input, output) {
        return Err(Error::OutputIsInput {
            path: output.to_owned(),
        });
    }
    Ok(())
}

/// Checks a set of outputs before any work: each is in an existing directory, has a file name,
/// names none of `inputs` and none of the other outputs. `outputs` pairs each path with the
/// name of the option that gave it, for the message.
pub fn check_output_set(outputs: &[(&str, &Path)], inputs: &[&Path]) -> Result<()> {
    for (k, &(option, path)) in outputs.iter().enumerate() {
        let problem = |reason: String| Error::Unsupported {
            path: path.to_owned(),
            reason,
        };
        let dir = output_dir(path);
        if !dir.is_dir() {
            return Err(problem(format!(
                "`{option}`: directory {} does not exist",
                dir.display()
            )));
        }
        if path.file_name().is_none() {
            return Err(problem(format!("`{option}`: not a file name")));
        }
        for input in inputs {
            ensure_distinct(input, path)?;
        }
        if let Some(&(other, other_path)) = outputs[..k].iter().find(|(_, p)| same_file(p, path)) {
            return Err(problem(format!(
                "`{option}` and `{other}` ({}) name the same file",
                other_path.display()
            )));
        }
    }
    Ok(())
}

/// While set, outputs are renamed into place without a sync each; [`sync_deferred`] flushes
/// them all at once. Set by [`defer_syncs`].
static DEFER_SYNCS: AtomicBool = AtomicBool::new(false);
/// The outputs written since [`defer_syncs`], not yet flushed.
static UNSYNCED: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// From now on, outputs are renamed into place without an `fsync` each, and
/// [`sync_deferred`] flushes all of them at once. For a batch that keeps a state file: an
/// output is recorded as up to date only after that flush, so a power cut in between leaves
/// outputs the next run finds unrecorded or changed and writes again. A process that is
/// killed or interrupted loses nothing either way (its written pages belong to the kernel).
/// Syncing each file costs about 1 ms of disk latency per output, a fifth of a batch of
/// 512 x 512 maps on two cores.
pub fn defer_syncs() {
    DEFER_SYNCS.store(true, Ordering::SeqCst);
}

/// Flushes every output written since [`defer_syncs`] to the disk: one `syncfs` per
/// filesystem on Linux, an `fsync` per file elsewhere.
pub fn sync_deferred() -> Result<()> {
    let files = std::mem::take(&mut *UNSYNCED.lock().unwrap_or_else(|p| p.into_inner()));
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::MetadataExt;
        use std::os::unix::io::AsRawFd;
        let mut devices = std::collections::BTreeSet::new();
        for path in &files {
            let Ok(file) = fs::File::open(path) else {
                continue; // replaced or removed since: nothing of ours to flush
            };
            let device = file.metadata().map(|m| m.dev()).unwrap_or(0);
            if devices.insert(device) {
                // SAFETY: syncfs only reads the descriptor, which `file` keeps open.
                if unsafe { libc::syncfs(file.as_raw_fd()) } != 0 {
                    return Err(Error::Io {
                        path: path.clone(),
                        source: std::io::Error::last_os_error(),
                    });
                }
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    for path in &files {
        if let Ok(file) = fs::File::open(path) {
            file.sync_all().map_err(|source| Error::Io {
                path: path.clone(),
                source,
            })?;
        }
    }
    Ok(())
}

/// Flushes `file`, to be renamed to `target`, to the disk (`fsync`) before the rename, so a
/// power cut never leaves a renamed but empty output; after [`defer_syncs`], only records
/// `target` for [`sync_deferred`].
///
/// On a rayon worker (a batch runs every file on one pool sized to the cores) the sync runs on a
/// short-lived helper thread while the worker keeps running other queued work, so the cores do
/// not idle through the disk's latency. The helper only waits on the disk; it computes nothing.
fn sync_file(file: &fs::File, target: &Path) -> std::io::Result<()> {
    if DEFER_SYNCS.load(Ordering::SeqCst) {
        UNSYNCED
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push(target.to_owned());
        return Ok(());
    }
    if rayon::current_thread_index().is_none() {
        return file.sync_all();
    }
    std::thread::scope(|scope| {
        let sync = scope.spawn(|| file.sync_all());
        while !sync.is_finished() {
            if rayon::yield_now() != Some(rayon::Yield::Executed) {
                std::thread::sleep(std::time::Duration::from_micros(50));
            }
        }
        sync.join()
            .unwrap_or_else(|_| Err(std::io::Error::other("the sync thread panicked")))
    })
}

/// Temporary files are created private (0600); an output gets the permissions of the file it
/// replaces, or the usual 0644 for a new file, so build farms and other users can read it.
fn set_output_mode(file: &fs::File, path: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = fs::metadata(path)
            .map(|m| m.permissions().mode() & 0o7777)
            .unwrap_or(0o644);
        file.set_permissions(fs::Permissions::from_mode(mode))?;
    }
    #[cfg(not(unix))]
    let _ = (file, path);
    Ok(())
}

/// The directory an output at `path` is written in (`.` for a bare file name).
pub fn output_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// A temporary file named `prefix...tmp` in the directory of `target`. A missing directory, or
/// one that cannot take the file, is reported naming the target and the directory: the
/// temporary name means nothing to the user.
///
/// The name carries this process's id (`.bumpbake-1234-XXXXXX.tmp`), so that a later run can tell
/// a file left by a killed process from one another process is still writing
/// ([`remove_stale_temporaries`]).
fn temp_beside(target: &Path, prefix: &str) -> Result<tempfile::NamedTempFile> {
    let prefix = format!("{prefix}{}-", std::process::id());
    let dir = output_dir(target);
    let problem = |reason: String| Error::Unsupported {
        path: target.to_owned(),
        reason,
    };
    match fs::metadata(&dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => return Err(problem(format!("{} is not a directory", dir.display()))),
        Err(_) => {
            return Err(problem(format!(
                "directory {} does not exist",
                dir.display()
            )))
        }
    }
    tempfile::Builder::new()
        .prefix(&prefix)
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(|e| Error::Io {
            path: target.to_owned(),
            source: std::io::Error::new(
                e.kind(),
                format!(
                    "cannot create a file in directory {}: {}",
                    dir.display(),
                    std::io::Error::from(e.kind())
                ),
            ),
        })
}

/// Writes every `(path, bytes)` or none, for commands with several outputs. Each file is written,
/// given its mode and synced to a temporary file beside its target first (a failure there leaves
/// nothing); then each existing target is moved aside and the temporary file renamed into place.
/// If a step fails, the targets this call renamed are removed and the moved-aside files put back,
/// so the disk is as it was; on success the moved-aside files are deleted.
pub fn write_all_or_none(files: Vec<(PathBuf, Vec<u8>)>) -> Result<()> {
    let mut staged = Vec::with_capacity(files.len());
    for (path, bytes) in files {
        let io_err = |source| Error::Io {
            path: path.clone(),
            source,
        };
        let mut temp = temp_beside(&path, ".bumpbake-")?;
        let pending = Pending::new(temp.path());
        temp.write_all(&bytes).map_err(io_err)?;
        set_output_mode(temp.as_file(), &path).map_err(io_err)?;
        sync_file(temp.as_file(), &path).map_err(io_err)?;
        staged.push((path, temp.into_temp_path(), pending));
    }
    // Puts a moved-aside file back over `target`.
    let restore = |target: &Path, backup: tempfile::TempPath| {
        if fs::rename(&backup, target).is_ok() {
            // Renamed away: its drop must not delete the (now restored) target's old path.
            let _ = backup.keep();
        }
    };
    // (target, what it held before, if anything)
    let mut done: Vec<(PathBuf, Option<tempfile::TempPath>)> = Vec::with_capacity(staged.len());
    let undo = |done: &mut Vec<(PathBuf, Option<tempfile::TempPath>)>| {
        for (target, backup) in done.drain(..).rev() {
            let _ = fs::remove_file(&target);
            if let Some(backup) = backup {
                restore(&target, backup);
            }
        }
    };
    for (path, temp, _pending) in staged {
        let io_err = |source| Error::Io {
            path: path.clone(),
            source,
        };
        let existing = fs::symlink_metadata(&path)
            .map(|m| m.is_file())
            .unwrap_or(false);
        let backup = if existing {
            let moved = temp_beside(&path, ".bumpbake-backup-").and_then(|t| {
                let backup = t.into_temp_path();
                fs::rename(&path, &backup).map(|()| backup).map_err(io_err)
            });
            match moved {
                Ok(backup) => Some(backup),
                Err(e) => {
                    undo(&mut done);
                    return Err(e);
                }
            }
        } else {
            None
        };
        if let Err(e) = temp.persist(&path) {
            if let Some(backup) = backup {
                restore(&path, backup);
            }
            undo(&mut done);
            return Err(io_err(e.error));
        }
        done.push((path, backup));
    }
    // Success: dropping the moved-aside files deletes them.
    Ok(())
}

/// Removes the temporary outputs a killed run left in `dir`: files named `.bumpbake-PID-*.tmp`
/// whose process PID no longer runs. A run that is interrupted removes its own; only SIGKILL or
/// a power cut leaves them, and the next batch over the folder clears them. Files of processes
/// still running (another shard writing the same folder) are left alone, and so are moved-aside
/// originals (`.bumpbake-backup-*`). Does nothing where process ids cannot be checked (no
/// `/proc`). Returns the files removed.
pub fn remove_stale_temporaries(dir: &Path) -> Vec<PathBuf> {
    let proc = Path::new("/proc/self");
    if !proc.exists() {
        return Vec::new();
    }
    let Ok(entries) = fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut removed = Vec::new();
    for entry in entries.filter_map(|e| e.ok()) {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some(rest) = name.strip_prefix(".bumpbake-") else {
            continue;
        };
        let Some((pid, _)) = rest.split_once('-') else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if !name.ends_with(".tmp") || pid == std::process::id() {
            continue;
        }
        let alive = Path::new("/proc").join(pid.to_string()).exists();
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        if !alive && is_file && fs::remove_file(entry.path()).is_ok() {
            removed.push(entry.path());
        }
    }
    removed
}

/// Bytes of output after which [`OutputFile`] asks the kernel to start writing them to the disk.
const WRITEBACK_BYTES: u64 = 8 << 20;

/// The temporary file an output is written to: a [`fs::File`] that, every [`WRITEBACK_BYTES`]
/// written, starts the kernel's writeback of those bytes (Linux `sync_file_range` with
/// `SYNC_FILE_RANGE_WRITE`, which queues the writes and returns). The `fsync` before the rename
/// then waits for the last few MiB only instead of the whole file: a 201 MB float OpenEXR spent
/// about 50 ms in that `fsync` after everything was computed. Elsewhere a plain file. The bytes
/// written are the same either way; only when they reach the disk changes.
pub struct OutputFile {
    file: fs::File,
    /// The position writes go to, and where the range not yet handed to writeback starts.
    pos: u64,
    unsubmitted: u64,
}

impl OutputFile {
    fn new(file: fs::File) -> Self {
        OutputFile {
            file,
            pos: 0,
            unsubmitted: 0,
        }
    }

    /// Starts the writeback of the bytes written since the last call, once there are enough.
    fn submit_written(&mut self) {
        let (start, end) = (self.unsubmitted, self.pos);
        if end < start.saturating_add(WRITEBACK_BYTES) {
            return;
        }
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            // SAFETY: a plain system call on an open descriptor with in-range integers. A
            // failure only means the bytes reach the disk at the `fsync` instead: ignored.
            unsafe {
                libc::sync_file_range(
                    self.file.as_raw_fd(),
                    start as libc::off64_t,
                    (end - start) as libc::off64_t,
                    libc::SYNC_FILE_RANGE_WRITE,
                );
            }
        }
        self.unsubmitted = end;
    }
}

impl OutputFile {
    /// Moves the bytes `from..end` down to `to` (`to <= from`) and cuts the file after them:
    /// what a writer that reserved room it did not use does to close the gap. The position is
    /// left at the new end.
    pub fn move_down(&mut self, from: u64, to: u64, end: u64) -> std::io::Result<()> {
        use std::io::{Read, Seek, SeekFrom};
        assert!(to <= from && from <= end, "a move down within the file");
        let mut buf = vec![0u8; 1 << 20];
        let mut done = 0;
        while from + done < end {
            let n = buf.len().min((end - from - done) as usize);
            self.file.seek(SeekFrom::Start(from + done))?;
            self.file.read_exact(&mut buf[..n])?;
            self.file.seek(SeekFrom::Start(to + done))?;
            self.file.write_all(&buf[..n])?;
            done += n as u64;
        }
        let new_end = to + (end - from);
        self.file.set_len(new_end)?;
        self.pos = self.file.seek(SeekFrom::Start(new_end))?;
        self.unsubmitted = self.unsubmitted.min(to);
        Ok(())
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.pos += n as u64;
        self.submit_written();
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl std::io::Seek for OutputFile {
    /// A seek (an OpenEXR offset table, a TIFF directory) restarts the range to hand over
    /// at the new position; what was skipped reaches the disk at the `fsync`.
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.pos = self.file.seek(to)?;
        self.unsubmitted = self.pos;
        Ok(self.pos)
    }
}

/// Runs `write` on a temporary file in `path`'s directory and renames it to `path` on success.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<OutputFile>) -> Result<()>,
) -> Result<()> {
    let io_err = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    let temp = temp_beside(path, ".bumpbake-")?;
    let _pending = Pending::new(temp.path());
    let (file, temp_path) = temp.into_parts();
    let mut writer = BufWriter::new(OutputFile::new(file));
    // On any error `temp_path` is dropped here, which deletes the partial file.
    write(&mut writer)?;
    let file = writer
        .into_inner()
        .map_err(|e| io_err(e.into_error()))?
        .file;
    set_output_mode(&file, path).map_err(io_err)?;
    sync_file(&file, path).map_err(io_err)?;
    drop(file);
    temp_path.persist(path).map_err(|e| io_err(e.error))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Seek, SeekFrom};

    /// Writes well past the writeback threshold, with a seek back into the middle (as an
    /// OpenEXR offset table does) and a write past where the seek began: the file holds exactly
    /// the bytes written, wherever the writeback ranges fell.
    #[test]
    fn writeback_ranges_leave_exactly_the_bytes_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.bin");
        let n = 3 * WRITEBACK_BYTES as usize + 12345;
        let mut expected: Vec<u8> = (0..n).map(|i| (i * 7 + i / 4093) as u8).collect();
        let patch_at = WRITEBACK_BYTES as usize + 17;
        write_atomically(&path, |w| {
            let io = |e| Error::Io {
                path: path.clone(),
                source: e,
            };
            for chunk in expected.chunks(1 << 20) {
                w.write_all(chunk).map_err(io)?;
            }
            w.seek(SeekFrom::Start(patch_at as u64)).map_err(io)?;
            w.write_all(&[0xAB; 64]).map_err(io)?;
            w.seek(SeekFrom::End(0)).map_err(io)?;
            w.write_all(b"tail").map_err(io)?;
            Ok(())
        })
        .unwrap();
        expected[patch_at..patch_at + 64].fill(0xAB);
        expected.extend_from_slice(b"tail");
        assert_eq!(fs::read(&path).unwrap(), expected);
    }

    /// Moving a tail of more than one copy buffer down closes the gap, cuts the file after it
    /// and leaves later writes at the new end.
    #[test]
    fn move_down_closes_a_gap_and_cuts_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("moved.bin");
        let n = (1 << 20) * 3 + 999;
        let bytes: Vec<u8> = (0..n).map(|i| (i * 13 + i / 7919) as u8).collect();
        let (from, to) = (5000usize, 1234usize);
        write_atomically(&path, |w| {
            let io = |e| Error::Io {
                path: path.clone(),
                source: e,
            };
            w.write_all(&bytes).map_err(io)?;
            w.flush().map_err(io)?;
            w.get_mut()
                .move_down(from as u64, to as u64, n as u64)
                .map_err(io)?;
            w.write_all(b"end").map_err(io)?;
            Ok(())
        })
        .unwrap();
        let mut expected = bytes[..to].to_vec();
        expected.extend_from_slice(&bytes[from..]);
        expected.extend_from_slice(b"end");
        assert!(fs::read(&path).unwrap() == expected);
    }
}
