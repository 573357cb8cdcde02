//! Dequantisation in the streaming pipeline: rows of heights in, top to bottom, rows of
//! dequantised heights out, with memory O(width x ([`REACH`] + [`BLOCK`])) whatever the map's
//! height, and the bits of [`dequantize`](super::dequantize) on the whole map.
//!
//! Every stage of method 2 has a bounded reach along a column, so a band of rows with a halo is
//! enough for each:
//! - the codes, the row sweeps and the sweep down go row by row as rows arrive (the sweep down
//!   carries one word a column from the rows above);
//! - the sweep up needs the rows below: a texel's distance counts only up to `2 REACH`
//!   half-texels (the contour start's reach), so the start of a block of [`BLOCK`] rows is
//!   final once `REACH` rows after it have arrived: the sweep up starts afresh `REACH` rows
//!   below the block (anything farther is beyond the reach) and writes the block on its way;
//! - the smoothing reads `m + 1` rows either side (8), the solver's `n` iterations `2 n` (12):
//!   a band of rows is smoothed, then solved, as soon as the rows its halo reads are.
//!
//! Under `wrap` the top rows read the last ones and the last rows the first: the first
//! [`RowDequantizer::late_rows`] rows of output (20) are computed after all the others, from
//! the first rows kept for the whole run, and come out last (the stream computes the normal
//! rows that read them last, `RowWindow`'s late rows).
//!
//! The same bits as the whole map: every texel of every stage is the same expression on the
//! same values in the same order whatever the rows around it are held in (the bands of
//! [`Smoother::band`] and [`Step::advance_band`] are the whole-map path's own functions).

use std::collections::VecDeque;

use super::*;

/// Rows of a block of the contour start: the sweep up of a block starts [`REACH`] rows below
/// it, so it costs `1 + REACH / BLOCK` row steps a row (the rows below are swept again for the
/// next block), and the first rows come out `BLOCK + REACH` rows after they went in.
pub const BLOCK: usize = 256;

/// How a row of heights becomes 8-bit codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CodeRule {
    /// `round(255 h)`: 8-bit inputs, and 16-bit ones but those widened by a shift.
    Levels,
    /// `c / 256` of the 16-bit code `c = round(65535 h)`: an 8-bit map widened to 16 bits by a
    /// shift ([`shifted_codes`]).
    Shifted,
}

/// Rows `lo..end` of a plane, contiguous, and its first `head` rows kept for the whole run
/// (`wrap` reads them at the end; they may also be filled late, [`Rolling::put_head`]).
/// Dropped rows are skipped, not moved: the rows left are moved to the front only once they
/// are at most half of the buffer, so a row is moved about once and the buffer's pages stay.
struct Rolling<T> {
    w: usize,
    lo: usize,
    /// Where row `lo` starts in `data`.
    off: usize,
    data: Vec<T>,
    head: Vec<T>,
    head_rows: usize,
}

impl<T: Copy + Default> Rolling<T> {
    /// An empty plane `w` wide whose first pushed row is `first`.
    fn new(w: usize, first: usize, head_rows: usize) -> Rolling<T> {
        Rolling {
            w,
            lo: first,
            off: 0,
            data: Vec::new(),
            head: vec![T::default(); head_rows * w],
            head_rows,
        }
    }

    /// The row after the last pushed.
    fn end(&self) -> usize {
        self.lo + (self.data.len() - self.off) / self.w.max(1)
    }

    /// `n` rows more, their values `fill`'s (which gets them zeroed); rows of the head get a
    /// copy.
    fn push_with(&mut self, n: usize, fill: impl FnOnce(&mut [T])) {
        let (at, y0) = (self.data.len(), self.end());
        self.data.resize(at + n * self.w, T::default());
        fill(&mut self.data[at..]);
        for y in y0..(y0 + n).min(self.head_rows) {
            let i = at + (y - y0) * self.w;
            self.head[y * self.w..(y + 1) * self.w].copy_from_slice(&self.data[i..i + self.w]);
        }
    }

    fn push(&mut self, row: &[T]) {
        let y = self.end();
        if y < self.head_rows {
            self.head[y * self.w..(y + 1) * self.w].copy_from_slice(row);
        }
        self.data.extend_from_slice(row);
    }

    /// Row `y` of the head, computed after rows beyond it were pushed.
    fn put_head(&mut self, y: usize, row: &[T]) {
        self.head[y * self.w..(y + 1) * self.w].copy_from_slice(row);
    }

    /// Rows `a..b`, all pushed and not dropped, or all in the head.
    fn rows(&self, a: usize, b: usize) -> &[T] {
        let w = self.w;
        if a >= self.lo && b <= self.end() {
            &self.data[self.off + (a - self.lo) * w..self.off + (b - self.lo) * w]
        } else {
            assert!(b <= self.head_rows, "rows {a}..{b} are held");
            &self.head[a * w..b * w]
        }
    }

    fn row(&self, y: usize) -> &[T] {
        self.rows(y, y + 1)
    }

    /// Forgets the rows below `y` (the head stays).
    fn drop_below(&mut self, y: usize) {
        let n = y.min(self.end()).saturating_sub(self.lo);
        if n == 0 {
            return;
        }
        self.off += n * self.w;
        self.lo += n;
        if 2 * self.off >= self.data.len() {
            self.data.copy_within(self.off.., 0);
            self.data.truncate(self.data.len() - self.off);
            self.off = 0;
        }
    }
}

/// The streamed dequantiser of one map: [`RowDequantizer::push`] its rows of heights in order,
/// [`RowDequantizer::pop`] the dequantised rows as they are ready: rows
/// `late_rows()..height`, then `0..late_rows()`.
pub struct RowDequantizer {
    w: usize,
    h: usize,
    edge: EdgeMode,
    rule: CodeRule,
    tuning: Tuning,
    isa: Isa,
    smoother: Smoother,
    /// Rows the solver's iterations reach either side.
    solve_reach: usize,
    late: usize,
    /// Rows pushed.
    pushed: usize,
    codes: Rolling<u8>,
    /// Per texel the rows' and the sweep down's distances, which become the start's bits once
    /// its block is finished: rows below `started` hold the start (its head, under wrap, too).
    d: Rolling<u32>,
    started: usize,
    /// The sweep down's state at the last row swept.
    down: Vec<u32>,
    /// Rows pushed, not yet swept along the row (a chunk of `LANES` goes at once).
    swept: usize,
    smooth: Rolling<f32>,
    /// Scratch the parallel bands borrow ([`Stash::lease`]).
    smooth_scratch: Stash<SmoothScratch>,
    rings: Stash<Rings>,
    row_scratch: Stash<RowScratch<u8>>,
    /// The next row to smooth and to solve (rows below `late` wait for the end under `wrap`).
    next_smooth: usize,
    next_final: usize,
    /// Bands of finished rows, and the rows of the first already given out.
    ready: VecDeque<Vec<f32>>,
    given: usize,
    /// Under `wrap`: whether the first smoothed rows and the first output rows are done.
    late_smoothed: bool,
    late_done: bool,
    /// Maps too short to stream: every row, dequantised whole at the end.
    whole: Option<Vec<f32>>,
}

/// The start's bits (`f32::to_bits`) as heights.
fn as_f32(bits: &[u32]) -> &[f32] {
    // SAFETY: `f32` and `u32` have one size and alignment, and every bit pattern is an `f32`
    // (the one `f32::from_bits` gives).
    unsafe { std::slice::from_raw_parts(bits.as_ptr().cast::<f32>(), bits.len()) }
}

/// A height whose code is not 0 to 255 (a float input): the streamed stage takes 8- and
/// 16-bit inputs only.
#[derive(Debug)]
pub struct OffCodes {
    /// The row.
    pub row: usize,
}

impl RowDequantizer {
    /// A dequantiser for a `width` x `height` map with `edge` beyond its border, its codes by
    /// `rule`.
    pub fn new(width: usize, height: usize, edge: EdgeMode, rule: CodeRule) -> RowDequantizer {
        let tuning = Tuning::default();
        let iterations = tuning.iterations_at(0);
        assert!(
            tuning.start == Start::Contours && tuning.smooth > 0 && iterations <= DEPTH,
            "the streamed stage runs the default method"
        );
        let smoother = Smoother::new(width, edge, &tuning);
        let solve_reach = 2 * iterations;
        let wrap = edge == EdgeMode::Wrap;
        let late = if wrap {
            smoother.m_all + solve_reach
        } else {
            0
        };
        // Under `wrap` the first rows are read at the end: by the last rows' smoothing and
        // iterations, and by the first rows', computed last (their halo reaches `solve_reach`
        // rows below them, whose smoothing reads `m_all` more).
        let head = if wrap {
            (late + solve_reach + smoother.m_all).min(height)
        } else {
            0
        };
        let whole = (height < 2 * (late + solve_reach + smoother.m_all) || width == 0)
            .then(|| Vec::with_capacity(width * height));
        RowDequantizer {
            w: width,
            h: height,
            edge,
            rule,
            tuning,
            isa: Isa::detect(),
            solve_reach,
            late: if whole.is_some() { 0 } else { late },
            pushed: 0,
            codes: Rolling::new(width, 0, head),
            d: Rolling::new(width, 0, head),
            started: 0,
            down: vec![pack(FAR, FAR); width],
            swept: 0,
            smooth: Rolling::new(width, if wrap { smoother.m_all } else { 0 }, head),
            smooth_scratch: Stash::default(),
            rings: Stash::default(),
            row_scratch: Stash::default(),
            next_smooth: if wrap { smoother.m_all } else { 0 },
            next_final: late,
            smoother,
            ready: VecDeque::new(),
            given: 0,
            late_smoothed: false,
            late_done: false,
            whole,
        }
    }

    /// How many of the first rows come out after all the others (under `wrap`; 0 otherwise).
    pub fn late_rows(&self) -> usize {
        self.late
    }

    /// The most bytes a `width`-wide map's stage holds (the planes' rows, the head under
    /// `wrap`, the rings), for the memory budget.
    pub fn bytes(width: usize, height: usize, edge: EdgeMode) -> u64 {
        let tuning = Tuning::default();
        let reach = 2 * tuning.iterations_at(0) + tuning.smooth + 1;
        let rows = if height < 8 * reach {
            // Dequantised whole: the heights, their codes and the plane.
            9 * height
        } else {
            // Codes of a block, the reach and the halos (1 byte); distances of the same
            // rows (4); start and smoothed rows of a block and halos (4 + 4); the output rows
            // queued (4); the head under wrap (1 + 4 + 4).
            let span = BLOCK + REACH + LANES + 2 * reach;
            let head = if edge == EdgeMode::Wrap {
                9 * 3 * reach
            } else {
                0
            };
            5 * span + 8 * (BLOCK + 2 * reach) + 4 * (BLOCK + reach) + head
        };
        (rows as u64 + 64) * width as u64 * 4 / 4 + (8 * 12 * 4 * width) as u64
    }

    /// Takes the next row of heights (`width` of them).
    pub fn push(&mut self, heights: &[f32]) -> Result<(), OffCodes> {
        assert_eq!(heights.len(), self.w, "a row is `width` heights");
        assert!(self.pushed < self.h, "every row was pushed");
        let row = self.pushed;
        self.pushed += 1;
        if let Some(all) = &mut self.whole {
            all.extend_from_slice(heights);
            if self.pushed == self.h {
                self.finish_whole(row)?;
            }
            return Ok(());
        }
        let mut codes = vec![0u8; self.w];
        let fits = match self.rule {
            CodeRule::Levels => fill_codes_isa(self.isa, &mut codes, heights),
            CodeRule::Shifted => {
                let mut fits = true;
                for (c, &h) in codes.iter_mut().zip(heights) {
                    let v = round_half_away(h * 65535.0);
                    fits &= (0.0..=65280.0).contains(&v);
                    *c = (v / 256.0) as u8;
                }
                fits
            }
        };
        if !fits {
            return Err(OffCodes { row });
        }
        self.codes.push(&codes);
        if self.pushed - self.swept == SWEPT_ROWS || self.pushed == self.h {
            self.sweep_rows();
        }
        self.advance();
        Ok(())
    }

    /// Appends the next dequantised row to `out`, if one is ready (and says whether it did).
    pub fn pop_into(&mut self, out: &mut Vec<f32>) -> bool {
        let w = self.w;
        let Some(band) = self.ready.front() else {
            return false;
        };
        out.extend_from_slice(&band[self.given * w..(self.given + 1) * w]);
        self.given += 1;
        if self.given * w >= band.len() {
            self.ready.pop_front();
            self.given = 0;
        }
        true
    }

    /// A map too short to stream, dequantised whole (the same function as the whole-map path).
    fn finish_whole(&mut self, last: usize) -> Result<(), OffCodes> {
        let all = self.whole.take().expect("the rows");
        let map = Grid::from_vec(self.w, self.h, all).expect("the pushed rows");
        let codes_fit = match self.rule {
            CodeRule::Levels => codes_of(map.data()).is_some(),
            CodeRule::Shifted => shifted_codes(map.data()).is_some(),
        };
        if !codes_fit {
            return Err(OffCodes { row: last });
        }
        let out = dequantize_owned(map, self.edge);
        if self.w > 0 {
            self.ready.push_back(out.into_vec());
        }
        Ok(())
    }

    /// The row sweeps (`LANES` rows a task) and the sweep down of the rows pushed since the
    /// last call, written in the distances' plane.
    fn sweep_rows(&mut self) {
        let (w, a, b, isa) = (self.w, self.swept, self.pushed, self.isa);
        let rows = <u8 as Code>::ROWS;
        let (codes, stash, down) = (&self.codes, &self.row_scratch, &mut self.down);
        self.d.push_with(b - a, |d| {
            // SAFETY: a `u32` and a `MaybeUninit<u32>` have one layout, and the row sweeps only
            // write (every word of their rows).
            let uninit = unsafe {
                std::slice::from_raw_parts_mut(
                    d.as_mut_ptr().cast::<std::mem::MaybeUninit<u32>>(),
                    d.len(),
                )
            };
            uninit
                .par_chunks_mut(LANES * w)
                .zip(codes.rows(a, b).par_chunks(LANES * w))
                .for_each(|(d, q)| rows(isa, d, q, w, &mut stash.lease(RowScratch::default)));
            for (y, row) in (a..b).zip(d.chunks_mut(w)) {
                if y > 0 {
                    down_row_u8(isa, down, codes.row(y - 1), codes.row(y), row);
                }
            }
        });
        self.swept = b;
    }

    /// Everything the rows pushed so far allow: start blocks, smoothed rows, solved rows.
    fn advance(&mut self) {
        let (h, m, reach) = (self.h, self.smoother.m_all, self.solve_reach);
        let wrap = self.edge == EdgeMode::Wrap;
        // Start blocks: rows s0..s1 are final once the rows REACH below them are swept.
        loop {
            let s0 = self.started;
            if s0 == h {
                break;
            }
            let s1 = (s0 + BLOCK).min(h);
            let e = (s1 - 1 + REACH).min(h - 1);
            if self.swept <= e {
                break;
            }
            self.start_block(s0, s1, e);
        }
        // Smoothed rows: those whose rows m below have a start (all of them at the end).
        let started = self.started;
        let smooth_to = if started == h {
            h
        } else {
            started.saturating_sub(m)
        };
        if smooth_to > self.next_smooth {
            self.smooth_rows(self.next_smooth, smooth_to);
            self.next_smooth = smooth_to;
        }
        // Under wrap the first m rows read the last ones: smoothed once those have a start.
        if wrap && started == h && !self.late_smoothed {
            self.smooth_rows(0, m);
            self.late_smoothed = true;
        }
        // Solved rows: those whose rows `reach` below are smoothed (all of them once every row
        // is; under wrap the last `reach` rows read the first smoothed rows, done last).
        let all_smoothed = self.smooth.end() == h && (!wrap || self.late_smoothed);
        let solve_to = if all_smoothed {
            h
        } else if wrap {
            self.smooth.end().saturating_sub(reach).min(h - reach)
        } else {
            self.smooth.end().saturating_sub(reach)
        };
        if solve_to > self.next_final {
            self.solve_rows(self.next_final, solve_to);
            self.next_final = solve_to;
        }
        // Under wrap the first rows, from the kept first rows and the last ones, come last.
        if wrap && self.next_final == h && !self.late_done {
            self.solve_rows(0, self.late);
            self.late_done = true;
        }
        // What no later row reads.
        let keep_codes = started
            .min(self.next_smooth)
            .min(self.next_final.saturating_sub(reach));
        self.codes.drop_below(keep_codes);
        self.d.drop_below(self.next_smooth.saturating_sub(m));
        self.smooth
            .drop_below(self.next_final.saturating_sub(reach));
    }

    /// The start of rows `s0..s1` (a block): the sweep up from row `e` (REACH rows below, or the
    /// map's last), the block's rows finished on the way (`finish_row`, which caps every
    /// distance at the reach), then their words become the start's rows. In strips of columns
    /// (the sweep is independent column by column).
    fn start_block(&mut self, s0: usize, s1: usize, e: usize) {
        let (w, isa) = (self.w, self.isa);
        let strips = w.div_ceil(STRIP);
        // Each strip's slices of the block's rows.
        let mut parts: Vec<Vec<&mut [u32]>> = (0..strips).map(|_| Vec::new()).collect();
        let lo = self.d.lo;
        let off = self.d.off;
        let block = &mut self.d.data[off + (s0 - lo) * w..off + (s1 - lo) * w];
        for row in block.chunks_mut(w) {
            for (part, strip) in parts.iter_mut().zip(row.chunks_mut(STRIP)) {
                part.push(strip);
            }
        }
        let codes = &self.codes;
        let finish = <u8 as Code>::FINISH;
        parts.into_par_iter().enumerate().for_each(|(k, mut rows)| {
            let (x0, x1) = (k * STRIP, ((k + 1) * STRIP).min(w));
            let mut state = vec![pack(FAR, FAR); x1 - x0];
            for y in (s0..=e).rev() {
                let cur = &codes.row(y)[x0..x1];
                if y < e {
                    up_row_u8(isa, &mut state, &codes.row(y + 1)[x0..x1], cur);
                }
                if y < s1 {
                    finish(isa, &state, rows[y - s0], cur);
                }
            }
        });
        for y in s0..s1.min(self.d.head_rows) {
            let row = self.d.row(y).to_vec();
            self.d.put_head(y, &row);
        }
        self.started = s1;
    }

    /// Smooths rows `r0..r1` of the start into the smoothed plane, in bands of
    /// [`STREAM_BAND`] rows side by side (the first rows under wrap go to its head, the others
    /// are pushed in order).
    fn smooth_rows(&mut self, r0: usize, r1: usize) {
        let (w, h) = (self.w, self.h);
        let (d, codes, smoother, stash) =
            (&self.d, &self.codes, &self.smoother, &self.smooth_scratch);
        let start = |a: usize, b: usize| as_f32(d.rows(a, b));
        let smooth = |out: &mut [f32]| {
            out.par_chunks_mut(STREAM_BAND * w)
                .enumerate()
                .for_each(|(k, xb)| {
                    let a = r0 + k * STREAM_BAND;
                    let b = a + xb.len() / w;
                    let win = smoother.window(a, b, h);
                    let mut halo = Vec::with_capacity(((win.b - win.a) as usize) * w);
                    for v in (win.a..win.r0).chain(win.r1..win.b) {
                        let r = win.row(v);
                        halo.extend_from_slice(start(r, r + 1));
                    }
                    xb.copy_from_slice(start(a, b));
                    let rows = codes.rows(a, b);
                    let mut sc = stash.lease(|| smoother.scratch());
                    smoother.band(&mut sc, &win, xb, &halo, |y| {
                        (Bounds::Codes(rows), (y as usize - a) * w)
                    });
                });
        };
        if r0 < self.smooth.lo {
            // Under wrap, the first rows, late: into the head.
            let mut xb = vec![0.0; (r1 - r0) * w];
            smooth(&mut xb);
            for (y, row) in (r0..r1).zip(xb.chunks(w)) {
                self.smooth.put_head(y, row);
            }
        } else {
            self.smooth.push_with(r1 - r0, smooth);
        }
    }

    /// Solves rows `r0..r1` from the smoothed plane, in bands of [`BAND_ROWS`] side by side,
    /// and queues them.
    fn solve_rows(&mut self, r0: usize, r1: usize) {
        let (w, h, edge, isa) = (self.w, self.h, self.edge, self.isa);
        let depth = self.tuning.iterations_at(0);
        let mut out = self.smooth.rows(r0, r1).to_vec();
        let (smooth, codes, tuning, stash) = (&self.smooth, &self.codes, &self.tuning, &self.rings);
        if depth > 0 && w > 0 {
            out.par_chunks_mut(BAND_ROWS * w)
                .enumerate()
                .for_each(|(k, xb)| {
                    let a = r0 + k * BAND_ROWS;
                    let win = Window::new(a, a + xb.len() / w, h, depth, edge);
                    let mut halo = Vec::with_capacity(((win.b - win.a) as usize) * w);
                    for v in (win.a..win.r0).chain(win.r1..win.b) {
                        halo.extend_from_slice(smooth.row(win.row(v)));
                    }
                    let mut window_codes = Vec::with_capacity(((win.b - win.a) as usize) * w);
                    for v in win.a..win.b {
                        window_codes.extend_from_slice(codes.row(win.row(v)));
                    }
                    let step = Step {
                        w,
                        h,
                        edge,
                        bounds: Bounds::Codes(&window_codes),
                        tuning,
                        tau: step_size(tuning),
                        k0: 0,
                        depth,
                        isa,
                        code_rows: CodeRows::Window,
                    };
                    let mut rings = stash.lease(|| Rings::new(w, depth));
                    step.advance_band(&win, xb, None, &halo, &mut rings);
                });
        }
        if !out.is_empty() {
            self.ready.push_back(out);
        }
    }
}

/// Rows pushed before their row sweeps run (in tasks of `LANES` rows side by side).
const SWEPT_ROWS: usize = 4 * LANES;

/// Rows of a band of the streamed smoothing: a batch of [`BLOCK`] rows is smoothed in bands
/// side by side. Each band smooths its halo's `2 (m + 1)` rows along the row too (12 % more
/// than its own at 136 rows).
pub const STREAM_BAND: usize = 128;

/// Values the tasks of a parallel loop borrow and give back, so that each thread's scratch is
/// made once per run, not once per task.
struct Stash<T>(std::sync::Mutex<Vec<T>>);

impl<T> Default for Stash<T> {
    fn default() -> Self {
        Stash(std::sync::Mutex::new(Vec::new()))
    }
}

impl<T> Stash<T> {
    /// A value from the stash, or a new one from `make`; back in the stash when dropped.
    fn lease(&self, make: impl FnOnce() -> T) -> Lease<'_, T> {
        let item = self.0.lock().unwrap_or_else(|e| e.into_inner()).pop();
        Lease {
            stash: self,
            item: Some(item.unwrap_or_else(make)),
        }
    }
}

/// A value borrowed from a [`Stash`].
struct Lease<'a, T> {
    stash: &'a Stash<T>,
    item: Option<T>,
}

impl<T> std::ops::Deref for Lease<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.item.as_ref().expect("leased")
    }
}

impl<T> std::ops::DerefMut for Lease<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        self.item.as_mut().expect("leased")
    }
}

impl<T> Drop for Lease<'_, T> {
    fn drop(&mut self) {
        if let Some(item) = self.item.take() {
            self.stash
                .0
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push(item);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A map of 8-bit codes: a smooth field (terraces of a few texels), a step of many codes
    /// and a patch of pseudo-random codes.
    fn codes_map(w: usize, h: usize, seed: u32) -> HeightMap {
        let mut state = seed.wrapping_mul(2654435761).wrapping_add(1);
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let mut v =
                    0.5 + 0.3 * (x / 7.0).sin() * (y / 13.0 + 0.4).cos() + 0.1 * (y / 97.0).sin();
                if x > 0.6 * w as f32 {
                    v += 0.05;
                }
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                if (i / w) % 300 < 9 && (i % w) < 5 {
                    v = (state % 256) as f32 / 255.0;
                }
                (v.clamp(0.0, 1.0) * 255.0).round() / 255.0
            })
            .collect();
        Grid::from_vec(w, h, data).unwrap()
    }

    /// Every row through the stage, in the order it gives them, put back in raster order.
    fn streamed(map: &HeightMap, edge: EdgeMode, rule: CodeRule) -> Vec<f32> {
        let (w, h) = (map.width(), map.height());
        let mut dq = RowDequantizer::new(w, h, edge, rule);
        let mut out = Vec::new();
        for row in map.data().chunks(w) {
            dq.push(row).unwrap();
            let mut r = Vec::new();
            while dq.pop_into(&mut r) {
                assert_eq!(r.len(), w);
                out.push(std::mem::take(&mut r));
            }
        }
        assert_eq!(out.len(), h, "every row came out");
        let late = dq.late_rows();
        let mut raster = Vec::with_capacity(w * h);
        for r in out[h - late..].iter().chain(&out[..h - late]) {
            raster.extend_from_slice(r);
        }
        raster
    }

    #[test]
    fn the_streamed_stage_gives_the_whole_maps_bits() {
        for &(w, h) in &[
            (23, 1300),
            (40, 801),
            (17, 79),
            (5, 3),
            (1, 200),
            (33, 2 * BLOCK + REACH + 5),
        ] {
            let map = codes_map(w, h, (w * h) as u32);
            for edge in [EdgeMode::Wrap, EdgeMode::Clamp, EdgeMode::Mirror] {
                let whole = dequantize(&map, edge);
                let rows = streamed(&map, edge, CodeRule::Levels);
                let differ = whole
                    .data()
                    .iter()
                    .zip(&rows)
                    .position(|(a, b)| a.to_bits() != b.to_bits());
                assert_eq!(differ, None, "{w} x {h} {edge}: first texel that differs");
            }
        }
    }
}
