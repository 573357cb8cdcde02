//! The bodies of bumpbake's fuzz targets. Each target in `fuzz_targets/` is one call into
//! [`targets`]; `tests/suite/fuzz_regressions.rs` compiles the same file and feeds it the saved
//! inputs in `tests/data/fuzz/`, so a regression test runs exactly the code the fuzzer ran.

pub mod targets;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, Ordering};

use targets::MAX_ALLOCATION;

/// The system allocator, aborting (a crash libFuzzer saves) with a backtrace on an allocation
/// above [`MAX_ALLOCATION`]: memory a forged header asked for ("a forged header cannot exhaust
/// memory", `bumpbake::io`). libFuzzer's own `-malloc_limit_mb` needs a sanitizer's allocator
/// hooks, which `--sanitizer none` builds lack.
pub struct CappedAlloc;

static REPORTING: AtomicBool = AtomicBool::new(false);

fn check(size: usize) {
    if size > MAX_ALLOCATION && !REPORTING.swap(true, Ordering::SeqCst) {
        // The report allocates; REPORTING lets those allocations through.
        eprintln!(
            "allocation of {size} bytes (over {MAX_ALLOCATION}) at:\n{}",
            std::backtrace::Backtrace::force_capture()
        );
        std::process::abort();
    }
}

// SAFETY: every call is forwarded to `System` unchanged; `check` only aborts.
unsafe impl GlobalAlloc for CappedAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        System.alloc(layout)
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        System.alloc_zeroed(layout)
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        check(new_size);
        System.realloc(ptr, layout, new_size)
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
}

#[global_allocator]
static ALLOCATOR: CappedAlloc = CappedAlloc;
