//! Temporary outputs still being written, so that an interrupted run leaves nothing behind.
//!
//! Every temporary file an output is written to ([`super::fs`]) is registered here until it is
//! renamed into place or deleted. A front end that handles SIGINT or SIGTERM calls
//! [`remove_pending_outputs_then`] from its handler: the files are removed and the handler's
//! continuation (normally `exit`) runs while the registry is still locked, so no new temporary
//! file can appear in between. Moved-aside originals of [`super::write_all_or_none`] are not
//! registered: an interruption in its brief rename phase leaves the original beside the target
//! as `.bumpbake-backup-*.tmp` rather than deleting it.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn pending() -> MutexGuard<'static, Vec<PathBuf>> {
    // A panic while the lock was held cannot leave the list inconsistent (push and swap_remove
    // only), so a poisoned lock is used as it is.
    PENDING
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A temporary output registered for removal on interruption, for as long as this lives.
pub(super) struct Pending(PathBuf);

impl Pending {
    /// Registers `path`.
    pub(super) fn new(path: &Path) -> Pending {
        pending().push(path.to_owned());
        Pending(path.to_owned())
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        let mut list = pending();
        if let Some(i) = list.iter().position(|p| *p == self.0) {
            list.swap_remove(i);
        }
    }
}

/// Removes every registered temporary output, then runs `then` (e.g. `std::process::exit`)
/// with the registry still locked, so that no other thread registers a new one first.
pub fn remove_pending_outputs_then<T>(then: impl FnOnce(usize) -> T) -> T {
    let list = pending();
    for path in list.iter() {
        let _ = std::fs::remove_file(path);
    }
    then(list.len())
}
