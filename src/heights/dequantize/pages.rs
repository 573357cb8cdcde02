//! Buffers of plain words on huge-page boundaries, for the streamed stages' blocks and bands.
//!
//! A streamed dequantisation of a 4096-wide map holds some 60 MiB of blocks at once (the
//! contour start's reach of rows, the bands in flight). Taken from the allocator as `Vec`s,
//! every 4 KiB page of them was a page fault on its first touch: 25,000 faults a run, measured
//! at about a seventh of the run's CPU (the kernel's fault handling and zeroing, the user's
//! `memset` of `Vec::resize`). A [`PageBuf`] of 2 MiB or more starts on a 2 MiB boundary and
//! asks the kernel (Linux: `madvise(MADV_HUGEPAGE)`) to back it by 2 MiB pages before it is
//! first touched, so a block of 4 MiB costs two faults; a buffer given back for reuse keeps
//! its values (every user writes all of a buffer before it reads any), so it is not cleared
//! again.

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

/// The huge page size asked for (x86-64 and AArch64 with 4 KiB base pages).
const HUGE: usize = 2 << 20;

/// A fixed-capacity buffer of `T`, aligned to [`HUGE`] when it is at least that large; `len`
/// values of it are in use (set by [`PageBuf::set_len`], at most the capacity).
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
        let align = if bytes >= HUGE {
            HUGE
        } else {
            std::mem::align_of::<T>()
        };
        Some(Layout::from_size_align(bytes, align).expect("a buffer's layout"))
    }

    /// A buffer of `n` zeros, asked for huge pages when it is large.
    pub(super) fn zeroed(n: usize) -> PageBuf<T> {
        let Some(layout) = Self::layout(n) else {
            return PageBuf {
                ptr: NonNull::dangling(),
                len: n,
                cap: n,
            };
        };
        // Not `alloc_zeroed`: for an alignment above the allocator's own it clears the memory
        // itself, touching every page before the advice could take effect.
        // SAFETY: the layout's size is not zero.
        let raw = unsafe { std::alloc::alloc(layout) };
        let Some(ptr) = NonNull::new(raw.cast::<T>()) else {
            std::alloc::handle_alloc_error(layout)
        };
        if layout.align() == HUGE {
            advise_huge(raw, layout.size());
        }
        // SAFETY: the allocation holds `layout.size()` bytes; zero bytes are `n` values of `T`.
        unsafe { std::ptr::write_bytes(raw, 0, layout.size()) };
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

/// Asks the kernel to back the whole huge pages of `bytes` bytes at `start` (2 MiB aligned) by
/// huge pages. Advice only: the kernel may ignore it, and nothing else changes.
fn advise_huge(start: *mut u8, bytes: usize) {
    #[cfg(target_os = "linux")]
    {
        let whole = bytes / HUGE * HUGE;
        // SAFETY: the range lies inside the allocation; the advice changes how pages are
        // backed, not their contents.
        unsafe {
            libc::madvise(start.cast(), whole, libc::MADV_HUGEPAGE);
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (start, bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_buffer_holds_its_values_and_keeps_them_across_lengths() {
        for n in [0, 1, 1000, HUGE / 4 + 3, HUGE / 2 * 3] {
            let mut b = PageBuf::<u32>::zeroed(n);
            assert_eq!(b.len(), n);
            assert!(b.iter().all(|&v| v == 0), "zeroed");
            if n * 4 >= HUGE {
                assert_eq!(b.as_ptr() as usize % HUGE, 0, "on a huge page boundary");
            }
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
