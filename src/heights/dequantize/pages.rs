//! Buffers of plain words, for the streamed stages' blocks and bands, reused without clearing.
//!
//! A streamed dequantisation of a 4096-wide map holds some 40 MiB of blocks at once (the
//! contour start's reach of rows, the bands in flight). Taken afresh from the allocator as
//! `Vec`s each time, every 4 KiB page of them was a page fault on its first touch: 25,000
//! faults a run, measured at about a seventh of the run's CPU (the kernel's fault handling and
//! zeroing, the user's `memset` of `Vec::resize`). A [`PageBuf`] given back for reuse keeps
//! its values (every user writes all of a buffer before it reads any), so it is neither
//! allocated nor cleared again.
//!
//! Huge pages were tried and dropped: buffers on 2 MiB boundaries with
//! `madvise(MADV_HUGEPAGE)` took half the faults, and ran 2 to 5 % faster back to back, but
//! after a pause (this project's VMs hand idle free memory back to their host in 2 MiB blocks,
//! the very ones a huge page is cut from) a 4096^2 dequantised run took 0.283 s with them
//! against 0.251 without, 0.330 against 0.263 and 0.312 against 0.312 in three tries (medians
//! of 9 to 11, a 1 s pause after `sync` before each run). A single run after a pause is the
//! common case of a command-line tool, and without them there is no alignment or advice to
//! get right. `madvise(MADV_POPULATE_WRITE)` (the pages made in one call) measured no faster.
//!
//! Nor are the buffers made ahead on a thread of their own. A prefault thread did that for a
//! while, announcing the buffers a 4096^2 run holds at its peak so that the stages waited for
//! them, until a count of page faults a thread showed that it had never touched them: LLVM had
//! folded its allocation and memset of zeros into one `calloc` (the prefault took 34 of a
//! run's 13,000 faults, the stages the rest). Made to touch them (the pointer passed through
//! `black_box`), it took 10,500, and the run was slower: 1.72 against 1.65 times `off` after a
//! pause, 1.63 against 1.54 back to back (the bench's 8-bit map, paired, 11 rounds): its faults
//! outlast the contour stage's lone first rows, and the stages waited for its buffers. So it
//! went, and a new buffer is a `calloc` as it in effect was.

use std::alloc::Layout;
use std::ptr::NonNull;

/// Values for which every bit pattern is a value (so a buffer's stale contents are values,
/// and zeroed memory is a buffer of zeros).
pub(super) trait Plain: Copy + Default + Send + Sync + 'static {
    /// A value no stage writes by itself, for tests that fill buffers with it before use.
    #[cfg(test)]
    const JUNK: Self;
}

impl Plain for u8 {
    #[cfg(test)]
    const JUNK: u8 = 0xA5;
}
impl Plain for u32 {
    #[cfg(test)]
    const JUNK: u32 = 0xDEAD_BEEF;
}
impl Plain for f32 {
    #[cfg(test)]
    const JUNK: f32 = f32::NAN;
}

/// A fixed-capacity buffer of `T`; `len` values of it are in use (set by
/// [`PageBuf::set_len`], at most the capacity).
pub(super) struct PageBuf<T: Plain> {
    ptr: NonNull<T>,
    len: usize,
    cap: usize,
}

// SAFETY: a `PageBuf` owns its allocation, as a `Vec` does; `T` is `Send + Sync`.
unsafe impl<T: Plain> Send for PageBuf<T> {}
// SAFETY: as above: shared access gives `&[T]` only.
unsafe impl<T: Plain> Sync for PageBuf<T> {}

impl<T: Plain> PageBuf<T> {
    /// The layout of a buffer of `cap` values (`None` when it needs no allocation).
    fn layout(cap: usize) -> Option<Layout> {
        let bytes = cap
            .checked_mul(std::mem::size_of::<T>())
            .expect("a buffer's size");
        if bytes == 0 {
            return None;
        }
        Some(Layout::from_size_align(bytes, std::mem::align_of::<T>()).expect("a buffer's layout"))
    }

    /// A buffer of `n` zeros (`calloc`: fresh pages are mapped zeroed, and first touched, so
    /// cleared by the kernel, by the stage that writes them).
    pub(super) fn zeroed(n: usize) -> PageBuf<T> {
        let Some(layout) = Self::layout(n) else {
            return PageBuf {
                ptr: NonNull::dangling(),
                len: n,
                cap: n,
            };
        };
        // SAFETY: the layout's size is not zero.
        let raw = unsafe { std::alloc::alloc_zeroed(layout) };
        let Some(ptr) = NonNull::new(raw.cast::<T>()) else {
            std::alloc::handle_alloc_error(layout)
        };
        PageBuf {
            ptr,
            len: n,
            cap: n,
        }
    }

    /// How many values the buffer can hold.
    pub(super) fn capacity(&self) -> usize {
        self.cap
    }

    /// Uses the first `n` values (at most the capacity), whatever they hold.
    pub(super) fn set_len(&mut self, n: usize) {
        assert!(n <= self.cap, "{n} values in a buffer of {}", self.cap);
        self.len = n;
    }
}

impl<T: Plain> std::ops::Deref for PageBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `len <= cap` values, all initialised (zeroed, then written as values).
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Plain> std::ops::DerefMut for PageBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`, and `&mut self` is the only access.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Plain> Drop for PageBuf<T> {
    fn drop(&mut self) {
        if let Some(layout) = Self::layout(self.cap) {
            // SAFETY: allocated in `zeroed` with this layout.
            unsafe { std::alloc::dealloc(self.ptr.as_ptr().cast(), layout) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_buffer_holds_its_values_and_keeps_them_across_lengths() {
        for n in [0, 1, 1000, (1 << 19) + 3, 3 << 20] {
            let mut b = PageBuf::<u32>::zeroed(n);
            assert_eq!(b.len(), n);
            assert!(b.iter().all(|&v| v == 0), "zeroed");
            for (i, v) in b.iter_mut().enumerate() {
                *v = i as u32;
            }
            b.set_len(n / 2);
            assert!(b.iter().enumerate().all(|(i, &v)| v == i as u32));
            b.set_len(n);
            assert!(b.iter().enumerate().all(|(i, &v)| v == i as u32));
        }
    }

    #[test]
    #[should_panic(expected = "values in a buffer of")]
    fn a_page_buffer_refuses_a_length_over_its_capacity() {
        PageBuf::<u8>::zeroed(10).set_len(11);
    }
}
