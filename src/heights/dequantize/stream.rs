//! Dequantisation in the streaming pipeline: rows of heights in, top to bottom, rows of
//! dequantised heights out, with memory O(width x ([`REACH`] + [`BLOCK`])) whatever the map's
//! height, and the bits of [`dequantize`](super::dequantize) on the whole map.
//!
//! Every stage of method 2 has a bounded reach along a column, so blocks of rows with a halo
//! are enough for each. Two stages, which a stream runs on two threads ([`ContourStage`],
//! [`SmoothStage`]; [`RowDequantizer`] chains them on one):
//! - the contour stage takes the rows as they arrive, as codes; a block's row sweeps and sweep
//!   down (which carries one word a column from the rows above) run when the block is
//!   finished. The sweep up needs the rows below, but its state at a row is decided by the
//!   nearest change of code below it in each column, and a texel's distances count only up to
//!   `2 REACH` half-texels (the contour start's reach): the start of a block of [`BLOCK`]
//!   rows is final once a change below it has arrived in every column, or the `REACH` rows
//!   after it (anything farther is beyond the reach), the sweep up starting at the block's
//!   last row from that state and finishing the block's texels on its way ([`StartBlock`]);
//! - the smoothing stage takes those blocks: its smoothing reads `m + 1` rows either side (8),
//!   the iterations `2 n` (12), so a band of rows is smoothed, then solved, as soon as the
//!   rows its halo reads are there.
//!
//! Under `wrap` the top rows read the last ones and the last rows the first: the first
//! [`SmoothStage::late_rows`] rows of output (20) are computed after all the others (block 0
//! is kept for the whole run) and come out last (the stream computes the normal rows that read
//! them last: `RowWindow::with_late_rows`).
//!
//! The same bits as the whole map: every texel of every stage is the same expression on the
//! same values in the same order whatever the rows around it are held in (the bands are the
//! whole-map path's own functions, [`Smoother::band`] and [`Step::advance_band`]).

use std::collections::VecDeque;

use super::pages::{PageBuf, Plain};
use super::*;

/// Rows of a block: the unit the contour stage finishes and hands on, at most `REACH` rows
/// after its last went in (as soon as a change of code below it is in for every column:
/// [`ContourStage`]). Every stage holds its planes a few blocks at a time, so the block sets
/// the memory a run touches, and every page of it is a page fault on its first touch (some
/// 3 us each on this project's VMs: a dequantised 4096^2 run's 13,000 faults at blocks of 128
/// rows were about a tenth of its CPU). Smaller blocks cost only what is done once a block
/// (a band's halo rows are not computed again: a band goes on with the rings of the band
/// above, `Smoother::band`, `Step::advance_band`). Measured at 4096 x 4096, 8-bit, 2
/// threads: blocks of 64 rows against 128, peak RSS 38 against 57 MiB, CPU 0.375 against
/// 0.404 s, paired 1.39 against 1.50 times `off` (21 rounds); before the bands went on from
/// the band above, 64 against 128 was 37 against 57 MiB and the same CPU (0.429 against
/// 0.433 s: the faults saved, the halos computed twice as often). 128 against 256 (when a
/// block's sweep up started `REACH` rows below it): 59 to 64 MiB against 89 to 96, CPU 0.345
/// against 0.436 s. Fewer than 64 rows would not hold a band's reach (the late rows, the
/// iterations' and the smoothing's: 40 rows).
pub const BLOCK: usize = 64;

/// Rows of a band of the streamed smoothing and iterations (a divisor of [`BLOCK`], so that a
/// band lies in one block).
pub const BAND: usize = 64;

/// How a row of heights becomes 8-bit codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CodeRule {
    /// `round(255 h)`: 8-bit inputs, and 16-bit ones but those widened by a shift.
    Levels,
    /// `c / 256` of the 16-bit code `c = round(65535 h)`: an 8-bit map widened to 16 bits by a
    /// shift ([`shifted_codes`]).
    Shifted,
}

/// A height whose code is not 0 to 255 (the streamed stages take 8- and 16-bit inputs only).
#[derive(Debug)]
pub struct OffCodes {
    /// The row.
    pub row: usize,
}

/// Buffers given back for reuse, shared by the stages: a block of 4096 x 64 words is 1 MiB,
/// which the allocator would map and unmap afresh each time (page faults and zeroing were a
/// fifth of a run's time): [`PageBuf`]s, reused without clearing.
#[derive(Clone, Default)]
struct Recycle<T: Plain>(std::sync::Arc<std::sync::Mutex<Vec<PageBuf<T>>>>);

impl<T: Plain> Recycle<T> {
    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<PageBuf<T>>> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A buffer of `n` values: a given-back one (its values are stale: every caller writes
    /// all of them before reading any), or a new one.
    fn take(&self, n: usize) -> PageBuf<T> {
        let mut stock = self.lock();
        while let Some(mut v) = stock.pop() {
            if v.capacity() >= n {
                v.set_len(n);
                return v;
            }
        }
        drop(stock);
        PageBuf::zeroed(n)
    }

    fn give(&self, v: PageBuf<T>) {
        let mut stock = self.lock();
        // A buffer is made only when the stock is empty, so the stock never holds more than
        // the most a run had in use at once: keeping them costs no memory at the peak. The
        // cap only bounds what a run that allocates oddly could keep.
        if stock.len() < STOCK_CAP {
            stock.push(v);
        }
    }
}

/// The most buffers of a kind a stock keeps (with blocks of 64 rows a run makes 10 to 11
/// blocks of codes, 8 to 9 of words, 7 to 8 of smoothed rows and of bands).
const STOCK_CAP: usize = 16;

/// The buffers both stages take from and give back to.
#[derive(Clone, Default)]
struct Recyclers {
    codes: Recycle<u8>,
    words: Recycle<u32>,
    heights: Recycle<f32>,
    /// The bands' rows (kept apart from the smoothed rows' blocks: when a band was half a
    /// block the two sizes grew into each other's buffers; both are 64 rows now).
    bands: Recycle<f32>,
}

/// Block `k` of a plane: rows `k BLOCK..` (fewer in the map's last block), one buffer each,
/// so blocks move between the stages without a copy.
struct Blocks<T: Plain> {
    w: usize,
    h: usize,
    first: usize,
    blocks: VecDeque<PageBuf<T>>,
    /// Under `wrap` block 0 is kept for the whole run (the last rows read its rows).
    keep_first: bool,
    kept: Option<PageBuf<T>>,
    recycle: Recycle<T>,
}

impl<T: Plain> Blocks<T> {
    fn new(w: usize, h: usize, keep_first: bool, recycle: Recycle<T>) -> Blocks<T> {
        Blocks {
            w,
            h,
            first: 0,
            blocks: VecDeque::new(),
            keep_first,
            kept: None,
            recycle,
        }
    }

    /// Rows of block `k`.
    fn rows_of(&self, k: usize) -> usize {
        BLOCK.min(self.h - k * BLOCK)
    }

    /// The blocks held end before this one.
    fn end_block(&self) -> usize {
        self.first + self.blocks.len()
    }

    /// Appends block `k` (the one after the last): the rows given, or a buffer whose values
    /// the caller writes before it reads them.
    fn add(&mut self, k: usize, rows: Option<PageBuf<T>>) {
        assert_eq!(k, self.end_block(), "blocks in order");
        let n = self.rows_of(k) * self.w;
        let rows = rows.unwrap_or_else(|| self.recycle.take(n));
        assert_eq!(rows.len(), n, "a block's rows");
        self.blocks.push_back(rows);
    }

    fn block(&self, k: usize) -> &[T] {
        if k < self.first {
            assert!(k == 0, "block {k} is held");
            self.kept.as_deref().expect("block 0 is kept")
        } else {
            &self.blocks[k - self.first]
        }
    }

    fn block_mut(&mut self, k: usize) -> &mut [T] {
        if k < self.first {
            assert!(k == 0, "block {k} is held");
            self.kept.as_deref_mut().expect("block 0 is kept")
        } else {
            &mut self.blocks[k - self.first]
        }
    }

    /// Rows `a..b`, in one block.
    fn rows(&self, a: usize, b: usize) -> &[T] {
        let k = a / BLOCK;
        debug_assert!(b <= (k + 1) * BLOCK, "rows {a}..{b} in one block");
        let o = k * BLOCK;
        &self.block(k)[(a - o) * self.w..(b - o) * self.w]
    }

    fn row(&self, y: usize) -> &[T] {
        self.rows(y, y + 1)
    }

    fn rows_mut(&mut self, a: usize, b: usize) -> &mut [T] {
        let (k, w) = (a / BLOCK, self.w);
        debug_assert!(b <= (k + 1) * BLOCK, "rows {a}..{b} in one block");
        let o = k * BLOCK;
        &mut self.block_mut(k)[(a - o) * w..(b - o) * w]
    }

    /// The rows of each of `bands` (row ranges, each in one block, none overlapping), to write
    /// side by side.
    fn bands_mut(&mut self, bands: &[std::ops::Range<usize>]) -> Vec<&mut [T]> {
        let (w, first) = (self.w, self.first);
        let mut out: Vec<Option<&mut [T]>> = bands.iter().map(|_| None).collect();
        let held = self.kept.iter_mut().map(|b| (0, b)).chain(
            self.blocks
                .iter_mut()
                .enumerate()
                .map(|(i, b)| (first + i, b)),
        );
        for (k, block) in held {
            let mut mine: Vec<usize> = (0..bands.len())
                .filter(|&i| bands[i].start / BLOCK == k)
                .collect();
            mine.sort_by_key(|&i| bands[i].start);
            let (mut rest, mut at): (&mut [T], usize) = (&mut block[..], k * BLOCK);
            for i in mine {
                let (a, b) = (bands[i].start, bands[i].end);
                let (_, tail) = std::mem::take(&mut rest).split_at_mut((a - at) * w);
                let (rows, tail) = tail.split_at_mut((b - a) * w);
                out[i] = Some(rows);
                (rest, at) = (tail, b);
            }
        }
        out.into_iter()
            .map(|rows| rows.expect("every band's block is held"))
            .collect()
    }

    /// Removes the first block held, to hand on (the contour stage's blocks, never kept).
    fn take_first(&mut self) -> PageBuf<T> {
        debug_assert!(!self.keep_first, "a kept block is not handed on");
        self.first += 1;
        self.blocks.pop_front().expect("a block")
    }

    /// Forgets the blocks that end at or before row `y`, their buffers given back (block 0
    /// under `wrap` moves to `kept`, for the last rows).
    fn drop_below(&mut self, y: usize) {
        while !self.blocks.is_empty() && (self.first + 1) * BLOCK <= y {
            let block = self.blocks.pop_front().expect("a block");
            if self.first == 0 && self.keep_first {
                self.kept = Some(block);
            } else {
                self.recycle.give(block);
            }
            self.first += 1;
        }
    }
}

/// A block of the contour start, from the contour stage to the smoothing stage: its rows'
/// codes and the start's bits.
pub struct StartBlock {
    /// The block's index (rows `k BLOCK..`).
    pub k: usize,
    codes: PageBuf<u8>,
    start: PageBuf<u32>,
}

/// The first stage: codes, the four sweeps and the start, block by block. The rows are held
/// as codes as they arrive; a block's row sweeps and sweep down run when it is finished, just
/// before its sweep up (each row's sweeps read its codes and the row above only, so the bits
/// are those of sweeping each row as it came), so the stage holds the words of one block, not
/// of the `REACH` rows below it too (4 bytes a texel of 512 rows: 8 MiB at 4096 wide).
pub struct ContourStage {
    w: usize,
    h: usize,
    rule: CodeRule,
    isa: Isa,
    pushed: usize,
    codes: Blocks<u8>,
    /// The rows' and the sweep down's distances, then the start's bits: of the block being
    /// finished only (its rows are swept when it is finished, not as they arrive, so the rows
    /// below it are held as codes alone).
    d: Blocks<u32>,
    /// The sweep down's state at the last row swept, and the codes of that row (the last
    /// of the block handed on before).
    down: Vec<u32>,
    above: Vec<u8>,
    scratch: RowScratch<u8>,
    /// The next block to finish.
    next: usize,
    /// The sweep up's state at the next block's last row, as far as the rows below it in have
    /// found it ([`first_change_row`]): rows searched, and whether a column has no change yet.
    entry: Vec<u32>,
    searched: usize,
    open: bool,
    /// The contour start's reach ([`Tuning::reach`]) and its limit in half-texels.
    reach: usize,
    limit: u16,
}

impl ContourStage {
    /// The stage for a `width` x `height` map whose codes are read by `rule`.
    fn new(width: usize, height: usize, rule: CodeRule, recycle: &Recyclers) -> ContourStage {
        ContourStage {
            w: width,
            h: height,
            rule,
            isa: Isa::detect(),
            pushed: 0,
            codes: Blocks::new(width, height, false, recycle.codes.clone()),
            d: Blocks::new(width, height, false, recycle.words.clone()),
            down: vec![pack(FAR, FAR); width],
            above: Vec::new(),
            scratch: RowScratch::default(),
            next: 0,
            entry: vec![pack(FAR, FAR); width],
            searched: 0,
            open: true,
            reach: Tuning::default().reach,
            limit: reach_limit(Tuning::default().reach),
        }
    }

    /// Takes the next row of heights; the blocks it finishes go to `out`.
    pub fn push(
        &mut self,
        heights: &[f32],
        out: &mut impl FnMut(StartBlock),
    ) -> Result<(), OffCodes> {
        assert_eq!(heights.len(), self.w, "a row is `width` heights");
        let (rule, isa) = (self.rule, self.isa);
        let codes = self.next_codes_row();
        let fits = match rule {
            CodeRule::Levels => fill_codes_isa(isa, codes, heights),
            CodeRule::Shifted => {
                let mut fits = true;
                for (c, &h) in codes.iter_mut().zip(heights) {
                    let (code, shifted) = shifted_code(h);
                    fits &= shifted;
                    *c = code;
                }
                fits
            }
        };
        if !fits {
            return Err(OffCodes { row: self.pushed });
        }
        self.pushed_row(out);
        Ok(())
    }

    /// Takes the next row as its 8-bit codes, `round(255 h)` of its heights (the codes of
    /// [`CodeRule::Levels`]: an 8-bit decoder's samples, without making heights of them).
    pub fn push_codes(&mut self, codes: &[u8], out: &mut impl FnMut(StartBlock)) {
        assert_eq!(codes.len(), self.w, "a row is `width` codes");
        assert_eq!(self.rule, CodeRule::Levels, "codes of the 8-bit levels");
        self.next_codes_row().copy_from_slice(codes);
        self.pushed_row(out);
    }

    /// The codes of the next row, to fill (a new block's buffers first, at a block's start).
    fn next_codes_row(&mut self) -> &mut [u8] {
        assert!(self.pushed < self.h, "every row was pushed");
        let y = self.pushed;
        let k = y / BLOCK;
        if k == self.codes.end_block() {
            self.codes.add(k, None);
        }
        self.codes.rows_mut(y, y + 1)
    }

    /// After the next row's codes are in: its sweeps, and the blocks it finishes to `out`.
    fn pushed_row(&mut self, out: &mut impl FnMut(StartBlock)) {
        self.pushed += 1;
        // Block `next` is final once its rows are in and, below it, a change of code in every
        // column or the rows REACH below it: the sweep up's state at its last row is then known
        // (searched a row at a time as they arrive, so a block goes on as early as it can).
        while self.next * BLOCK < self.h {
            let (s0, s1) = (self.next * BLOCK, ((self.next + 1) * BLOCK).min(self.h));
            let e = s1.saturating_add(self.reach - 1).min(self.h - 1);
            let last = s1 - 1;
            while self.open && last + self.searched < e && last + self.searched + 1 < self.pushed {
                let (y, k) = (last + self.searched, self.searched);
                let (cur, below) = (self.codes.row(y), self.codes.row(y + 1));
                self.open = first_change_u8(self.isa, &mut self.entry, below, cur, k);
                self.searched += 1;
            }
            if self.pushed < s1 || (self.open && last + self.searched < e) {
                break;
            }
            self.d.add(self.next, None);
            // LANES divides BLOCK: chunks of rows from the block's start, as when they were
            // swept on arrival (a row's sweeps depend on its codes and the row above only).
            for a in (s0..s1).step_by(LANES) {
                self.sweep_rows(a, (a + LANES).min(s1));
            }
            let mut entry = std::mem::take(&mut self.entry);
            self.start_block(s0, s1, &mut entry);
            entry.fill(pack(FAR, FAR));
            (self.entry, self.searched, self.open) = (entry, 0, true);
            self.above.clear();
            self.above.extend_from_slice(self.codes.row(s1 - 1));
            let block = StartBlock {
                k: self.next,
                codes: self.codes.take_first(),
                start: self.d.take_first(),
            };
            self.next += 1;
            out(block);
        }
    }

    /// The map's width.
    pub fn width(&self) -> usize {
        self.w
    }

    /// Whether [`ContourStage::push_codes`] takes this stage's rows (its codes are the 8-bit
    /// levels').
    pub fn takes_codes(&self) -> bool {
        self.rule == CodeRule::Levels
    }

    /// The row sweeps and the sweep down of rows `a..b` (a chunk of `LANES` rows of the block
    /// being finished, or its last rows), after those of the rows above.
    fn sweep_rows(&mut self, a: usize, b: usize) {
        let (w, isa) = (self.w, self.isa);
        let rows = <u8 as Code>::ROWS;
        let d = self.d.rows_mut(a, b);
        // SAFETY: a `u32` and a `MaybeUninit<u32>` have one layout, and the row sweeps only
        // write (every word of their rows).
        let uninit = unsafe {
            std::slice::from_raw_parts_mut(
                d.as_mut_ptr().cast::<std::mem::MaybeUninit<u32>>(),
                d.len(),
            )
        };
        rows(isa, uninit, self.codes.rows(a, b), w, &mut self.scratch);
        for y in a.max(1)..b {
            // The row above a block's first is the last of the block handed on before.
            let prev = if y % BLOCK == 0 {
                &self.above[..]
            } else {
                self.codes.row(y - 1)
            };
            let cur = self.codes.row(y);
            down_row_u8(isa, &mut self.down, prev, cur, self.d.rows_mut(y, y + 1));
        }
    }

    /// The start of rows `s0..s1` (a block): the sweep up from its last row, where `state` is
    /// the sweep's state (from the nearest change of code below each column within the reach:
    /// [`first_change_row`], the same words as a sweep up from `REACH` rows below), the block's
    /// rows finished on the way (`finish_row`, which caps every distance at the reach).
    fn start_block(&mut self, s0: usize, s1: usize, state: &mut [u32]) {
        let finish = <u8 as Code>::FINISH;
        for y in (s0..s1).rev() {
            if y + 1 < s1 {
                up_row_u8(self.isa, state, self.codes.row(y + 1), self.codes.row(y));
            }
            finish(
                self.isa,
                state,
                self.d.rows_mut(y, y + 1),
                self.codes.row(y),
                self.limit,
            );
        }
    }
}

/// The second stage: the start's smoothing and the iterations, band by band, from the contour
/// stage's blocks; the rows come out `late_rows()..height`, then `0..late_rows()`.
pub struct SmoothStage {
    w: usize,
    h: usize,
    edge: EdgeMode,
    tuning: Tuning,
    isa: Isa,
    smoother: Smoother,
    solve_reach: usize,
    late: usize,
    codes: Blocks<u8>,
    start: Blocks<u32>,
    smooth: Blocks<f32>,
    /// Rows whose start has arrived.
    started: usize,
    /// The next band to smooth and to solve (rows below `late` wait for the end under `wrap`).
    next_smooth: usize,
    next_final: usize,
    late_smoothed: bool,
    late_done: bool,
    scratch: Stash<SmoothScratch>,
    rings: Stash<Rings>,
    /// Bands of finished rows, and the rows of the first already given out.
    ready: VecDeque<PageBuf<f32>>,
    given: usize,
    bands: Recycle<f32>,
}

impl SmoothStage {
    /// The stage for a `width` x `height` map with `edge` beyond its border.
    fn new(width: usize, height: usize, edge: EdgeMode, recycle: &Recyclers) -> SmoothStage {
        let tuning = Tuning::default();
        let iterations = tuning.iterations_at(0);
        assert!(
            tuning.start == Start::Contours && tuning.smooth > 0 && iterations <= DEPTH,
            "the streamed stages run the default method"
        );
        let smoother = Smoother::new(width, edge, &tuning);
        let solve_reach = 2 * iterations;
        let wrap = edge == EdgeMode::Wrap;
        let late = late_rows(edge, &tuning);
        // The first rows the last ones and the late ones read (within block 0, kept).
        debug_assert!(late + solve_reach + smoother.m_all <= BAND);
        SmoothStage {
            w: width,
            h: height,
            edge,
            isa: Isa::detect(),
            solve_reach,
            late,
            codes: Blocks::new(width, height, wrap, recycle.codes.clone()),
            start: Blocks::new(width, height, wrap, recycle.words.clone()),
            smooth: Blocks::new(width, height, wrap, recycle.heights.clone()),
            bands: recycle.bands.clone(),
            started: 0,
            // Under wrap the first m rows are smoothed and the first `late` solved at the end.
            next_smooth: if wrap { smoother.m_all } else { 0 },
            next_final: late,
            late_smoothed: !wrap,
            late_done: !wrap,
            scratch: Stash::default(),
            rings: Stash::default(),
            smoother,
            tuning,
            ready: VecDeque::new(),
            given: 0,
        }
    }

    /// How many of the first rows come out after all the others (under `wrap`; 0 otherwise).
    pub fn late_rows(&self) -> usize {
        self.late
    }

    /// Takes the contour stage's next block.
    pub fn push(&mut self, block: StartBlock) {
        let k = block.k;
        self.codes.add(k, Some(block.codes));
        self.start.add(k, Some(block.start));
        self.smooth.add(k, None);
        self.started = ((k + 1) * BLOCK).min(self.h);
        self.advance();
    }

    /// Whether every row has come out.
    pub fn done(&self) -> bool {
        self.late_done && self.next_final == self.h && self.ready.is_empty()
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
            if let Some(band) = self.ready.pop_front() {
                self.bands.give(band);
            }
            self.given = 0;
        }
        true
    }

    /// The rows of the next band ready (those [`SmoothStage::pop_into`] has not given out),
    /// whole: no copy, and its buffer comes back for reuse when the [`ReadyRows`] is dropped.
    pub fn pop_ready(&mut self) -> Option<ReadyRows> {
        let band = self.ready.pop_front()?;
        let from = std::mem::take(&mut self.given);
        Some(ReadyRows {
            rows: band,
            from,
            w: self.w,
            recycle: self.bands.clone(),
        })
    }

    /// Every band the blocks so far allow (the bands ready at once side by side).
    fn advance(&mut self) {
        let (h, m, reach) = (self.h, self.smoother.m_all, self.solve_reach);
        let all = self.started == h;
        // Smoothed bands, in order: a band reads the start's rows up to m below it (past the
        // map's end under wrap: block 0's, kept).
        let mut bands = Vec::new();
        while self.next_smooth < h {
            let a = self.next_smooth;
            let b = ((a / BAND + 1) * BAND).min(h);
            if !all && b + m > self.started {
                break;
            }
            bands.push(a..b);
            self.next_smooth = b;
        }
        // Under wrap the first m rows read the last ones.
        if all && !self.late_smoothed {
            bands.push(0..m);
            self.late_smoothed = true;
        }
        // Each band smoothed from the start's rows into the smoothed plane's (its halo the
        // start's rows above and below it, read in their blocks).
        let band = SmoothBand {
            w: self.w,
            h: self.h,
            smoother: &self.smoother,
            start: &self.start,
            codes: &self.codes,
            scratch: &self.scratch,
        };
        let rows = self.smooth.bands_mut(&bands);
        bands
            .par_iter()
            .zip(rows)
            .for_each(|(b, rows)| band.smooth(b.start, b.end, rows));
        // Solved bands, in order: a band reads the smoothed rows up to `reach` below it (under
        // wrap the last bands read the first m rows, smoothed at the end).
        let mut bands = Vec::new();
        while self.next_final < h {
            let a = self.next_final;
            let b = ((a / BAND + 1) * BAND).min(h);
            let ready = if b + reach <= h {
                self.next_smooth >= b + reach
            } else {
                self.next_smooth == h && self.late_smoothed
            };
            if !ready {
                break;
            }
            bands.push(a..b);
            self.next_final = b;
        }
        // Under wrap the first `late` rows, from the last smoothed rows and block 0, come last.
        if self.next_final == h && !self.late_done {
            bands.push(0..self.late);
            self.late_done = true;
        }
        let solved: Vec<PageBuf<f32>> = bands
            .par_iter()
            .map(|band| self.solve_band(band.start, band.end))
            .collect();
        self.ready
            .extend(solved.into_iter().filter(|rows| !rows.is_empty()));
        // What no later band reads (block 0 stays under wrap).
        let (smoothing, solving) = (
            self.next_smooth.saturating_sub(m),
            self.next_final.saturating_sub(reach),
        );
        self.codes.drop_below(smoothing.min(solving));
        self.start.drop_below(smoothing);
        self.smooth.drop_below(solving);
    }

    /// Rows `a..b` (in one band), solved from the smoothed plane.
    fn solve_band(&self, a: usize, b: usize) -> PageBuf<f32> {
        let (w, h) = (self.w, self.h);
        let depth = self.tuning.iterations_at(0);
        let mut xb = self.bands.take((b - a) * w);
        if depth == 0 || w == 0 {
            xb.copy_from_slice(self.smooth.rows(a, b));
        } else {
            let win = Window::new(a, b, h, depth, self.edge);
            // The halo's rows and the window's codes read where they lie, in the blocks.
            let halo = |v: isize, _y: bool| self.smooth.row(win.row(v));
            let codes = |r: usize| self.codes.row(r);
            let step = Step {
                w,
                h,
                edge: self.edge,
                bounds: Bounds::Codes(&[]),
                tuning: &self.tuning,
                tau: step_size(&self.tuning),
                k0: 0,
                depth,
                isa: self.isa,
                code_rows: CodeRows::Rows(&codes),
            };
            // The rings the band above stopped in, if it is done: this band goes on with
            // its wavefront (`Step::advance_band`).
            let mut rings = self.rings.lease_preferring(
                |r| r.stopped == Some((a as isize, 0)),
                || Rings::new(w, depth),
            );
            step.advance_band(
                &win,
                Some(self.smooth.rows(a, b)),
                &mut xb,
                None,
                &halo,
                &mut rings,
            );
        }
        xb
    }
}

/// What the smoothing of a band reads: the start and the codes, and the stage's scratch.
struct SmoothBand<'s> {
    w: usize,
    h: usize,
    smoother: &'s Smoother,
    start: &'s Blocks<u32>,
    codes: &'s Blocks<u8>,
    scratch: &'s Stash<SmoothScratch>,
}

impl SmoothBand<'_> {
    /// Rows `a..b` (in one block) of the start, smoothed into `out`.
    fn smooth(&self, a: usize, b: usize, out: &mut [f32]) {
        let w = self.w;
        let win = self.smoother.window(a, b, self.h);
        // The halo's rows read where they lie, in the blocks.
        let halo = |v: isize| as_f32(self.start.row(win.row(v)));
        let (start, codes) = (as_f32(self.start.rows(a, b)), self.codes.rows(a, b));
        // The ring the band above stopped in, if it is done: this band goes on with it
        // (`Smoother::band`).
        let mut scratch = self.scratch.lease_preferring(
            |sc| sc.stopped == Some(a as isize),
            || self.smoother.scratch(),
        );
        self.smoother
            .band(&mut scratch, &win, Some(start), out, &halo, |y| {
                (Bounds::Codes(codes), (y as usize - a) * w)
            });
    }
}

/// Dequantised rows handed on whole ([`SmoothStage::pop_ready`]): a band's rows, in order; its
/// buffer goes back to the stage's stock when dropped (on whichever thread).
pub struct ReadyRows {
    rows: PageBuf<f32>,
    /// Rows of the buffer given out before.
    from: usize,
    w: usize,
    recycle: Recycle<f32>,
}

impl ReadyRows {
    /// How many rows.
    pub fn len(&self) -> usize {
        (self.rows.len() / self.w.max(1)).saturating_sub(self.from)
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row `i` (of [`ReadyRows::len`]).
    pub fn row(&self, i: usize) -> &[f32] {
        let r = self.from + i;
        &self.rows[r * self.w..(r + 1) * self.w]
    }
}

impl Drop for ReadyRows {
    fn drop(&mut self) {
        // An empty buffer in its place: it owns no memory.
        self.recycle
            .give(std::mem::replace(&mut self.rows, PageBuf::zeroed(0)));
    }
}

/// Rows at the top a streamed map's output gives last under `wrap` (0 otherwise): those whose
/// smoothing or iterations read the map's last rows, `m + 1` for the smoothing and `2 n` more
/// for the `n` iterations (20).
fn late_rows(edge: EdgeMode, tuning: &Tuning) -> usize {
    if edge == EdgeMode::Wrap {
        Smoother::reach_of(tuning) + 2 * tuning.iterations_at(0)
    } else {
        0
    }
}

/// The start's bits (`f32::to_bits`) as heights.
fn as_f32(bits: &[u32]) -> &[f32] {
    // SAFETY: `f32` and `u32` have one size and alignment, and every bit pattern is an `f32`
    // (the one `f32::from_bits` gives).
    unsafe { std::slice::from_raw_parts(bits.as_ptr().cast::<f32>(), bits.len()) }
}

/// Both stages on one thread: [`RowDequantizer::push`] the rows of heights in order,
/// [`RowDequantizer::pop_into`] the dequantised rows as they are ready (rows
/// `late_rows()..height`, then `0..late_rows()`). Maps of fewer than [`BAND`] rows are
/// dequantised whole at the end (the same function as the whole-map path).
pub struct RowDequantizer {
    contour: ContourStage,
    smooth: SmoothStage,
    /// The rows of a map dequantised whole (too short for the bands), until the last.
    whole: Option<Vec<f32>>,
    pushed: usize,
}

impl RowDequantizer {
    /// A dequantiser for a `width` x `height` map with `edge` beyond its border, its codes by
    /// `rule`.
    pub fn new(width: usize, height: usize, edge: EdgeMode, rule: CodeRule) -> RowDequantizer {
        let recycle = Recyclers::default();
        RowDequantizer {
            contour: ContourStage::new(width, height, rule, &recycle),
            smooth: SmoothStage::new(width, height, edge, &recycle),
            whole: Self::whole(width, height).then(Vec::new),
            pushed: 0,
        }
    }

    /// Rows of output a stream with a decode thread queues between the smoothing stage and the
    /// kernel, beyond the kernel's own bands: two blocks (counted by the stream, not in
    /// [`RowDequantizer::bytes`], which is the stages' own). The stage's rows come a block at a
    /// time, so with room for two it finishes the next block while the kernel works through
    /// the last; with room for a band or two (the plain stream's queue) the stages waited on
    /// the kernel and the kernel on them, two cores 1.5 busy. Measured on the 8-bit 4096^2
    /// bench map, 2 threads, medians of 9, with blocks of 256 rows: 0.328 s with the plain
    /// queue, 0.283 / 0.262 / 0.254 / 0.256 s with 300 / 450 / 600 / 1000 rows (`off`: 0.198
    /// s). With blocks of 128 (two blocks: 256 rows), 256 / 384 / 512 rows gave 0.228 / 0.212
    /// / 0.222 s in one loop and 0.259 / 0.251 / - in another: within the machine's noise.
    /// With blocks of 64 (128 rows) against 256 rows, paired 1.44 / 1.47 and 1.47 / 1.46 times
    /// `off` in two loops of 21 rounds: the same.
    pub const QUEUED_ROWS: usize = 2 * BLOCK;

    /// Whether a map of this size is dequantised whole: too short for the bands (its rows are
    /// few, so its memory is small).
    pub fn whole(width: usize, height: usize) -> bool {
        height < BAND || width == 0
    }

    /// How many of the first rows come out after all the others (under `wrap`; 0 otherwise).
    pub fn late_rows(&self) -> usize {
        Self::late_rows_for(self.contour.w, self.contour.h, self.smooth.edge)
    }

    /// [`RowDequantizer::late_rows`] of a `width` x `height` map under `edge`.
    pub fn late_rows_for(width: usize, height: usize, edge: EdgeMode) -> usize {
        if Self::whole(width, height) {
            0
        } else {
            late_rows(edge, &Tuning::default())
        }
    }

    /// Whether a `width` x `height` map is better dequantised in memory than streamed: when the
    /// stages would hold more than the whole map does there, about 7 bytes a texel (its heights,
    /// codes and the bands' copies; measured peak RSS 6.4 bytes a texel at 4096 x 4096, 7.3 at
    /// 16384 x 700), which is the case below about 1260 rows (the stages are counted at about
    /// 8.6 KiB a column under `wrap`, [`RowDequantizer::bytes`]; 1175 rows under the other
    /// edge modes). The pixels written are the same either way (the files' chunks may differ:
    /// a streamed PNG is written band by band).
    pub fn whole_is_smaller(width: usize, height: usize, edge: EdgeMode) -> bool {
        Self::bytes(width, height, edge) > 7 * width as u64 * height as u64
    }

    /// Whether the map goes through the two stages (else it is dequantised whole at the end).
    pub fn streams(&self) -> bool {
        self.whole.is_none()
    }

    /// The two stages, to run on two threads (`None` for a map dequantised whole).
    pub fn into_stages(self) -> Option<(ContourStage, SmoothStage)> {
        self.whole.is_none().then_some((self.contour, self.smooth))
    }

    /// The most bytes the stages of a `width`-wide map hold at once (blocks of codes, distances,
    /// start and smoothed rows, the queued output, scratch), for the memory budget.
    pub fn bytes(width: usize, height: usize, edge: EdgeMode) -> u64 {
        let w = width as u64;
        if Self::whole(width, height) {
            // The heights, their codes, the plane and the output.
            return 13 * w * height as u64;
        }
        let (block, band) = (BLOCK as u64 * w, BAND as u64 * w);
        // The contour stage: the codes of the reach's blocks, the one being finished and the
        // one coming in (a byte a texel), the words of the one being finished (4 bytes), and
        // two on their way (one queued, one being sent: 5 bytes).
        let contour = block * ((REACH / BLOCK) as u64 + 2) + 4 * block + 2 * 5 * block;
        // The smoothing stage: three blocks of codes, start and smoothed rows (9 bytes), and
        // block 0 of each under wrap; at most 4 bands at once (the pool's cap), each its rows,
        // its smoothing's rings (38 rows) and the solver's (72 rows and its spare row at the
        // default 6 iterations), and the 4 KiB pages they lay their rings out in (7 the
        // solver's, `Rings`, and 2 the smoothing's; the halos and codes are read in place);
        // the rows queued (at most two bands and a block at the end), and
        // the buffers given back (two blocks a plane and a band: a stock keeps what was
        // given back while the stages take afresh what they need next).
        let kept = if edge == EdgeMode::Wrap { 9 * block } else { 0 };
        let per_band = 4 * band + 4 * (38 + 73) * w + 9 * 4096;
        let given_back = 2 * 9 * block + 4 * band;
        let smoothing = 3 * 9 * block + kept + 4 * per_band + 4 * (2 * band + block) + given_back;
        // Measured with blocks of 64 rows at 4096 x 4096 (8-bit): peak RSS 27 to 29 MiB at
        // one thread, 32 to 40 at 2 and 16 threads under wrap and clamp, against the whole
        // run's estimate with this term and the queue to the kernel of 49 MiB under wrap, 46
        // under clamp; at 2048 x 8192 20 to 29 against 30, at 16384 x 16384 86 to 133 against
        // 158. Maps 1024 wide or less exceed it by up to 3 MiB at 2 to 16 threads (512 x
        // 20000: 18 to 20 MiB against 17; the process's own few MiB), as the plain stream does.
        contour + smoothing
    }

    /// Takes the next row of heights (`width` of them).
    pub fn push(&mut self, heights: &[f32]) -> Result<(), OffCodes> {
        self.pushed += 1;
        if let Some(all) = &mut self.whole {
            all.extend_from_slice(heights);
            if self.pushed == self.contour.h {
                // The whole-map path's own choice of codes (shifted or not, f32 codes for
                // heights off 0..=255), so the same bits; its rows queued as one band.
                let (w, h) = (self.contour.w, self.contour.h);
                let map = Grid::from_vec(w, h, std::mem::take(all)).expect("the pushed rows");
                let x = dequantize_owned(map, self.smooth.edge).into_vec();
                if !x.is_empty() {
                    let mut rows = PageBuf::zeroed(x.len());
                    rows.copy_from_slice(&x);
                    self.smooth.ready.push_back(rows);
                }
            }
            return Ok(());
        }
        let smooth = &mut self.smooth;
        self.contour.push(heights, &mut |block| smooth.push(block))
    }

    /// Appends the next dequantised row to `out`, if one is ready (and says whether it did).
    pub fn pop_into(&mut self, out: &mut Vec<f32>) -> bool {
        self.smooth.pop_into(out)
    }
}

/// Values the tasks of a parallel loop borrow and give back, so that each thread's scratch is
/// made once per run, not once per task.
struct Stash<T>(std::sync::Mutex<Vec<T>>);

impl<T> Default for Stash<T> {
    fn default() -> Self {
        Stash(std::sync::Mutex::new(Vec::new()))
    }
}

impl<T> Stash<T> {
    /// A value from the stash (one for which `wanted` holds if it has one), or a new one from
    /// `make`; back in the stash when dropped.
    fn lease_preferring(
        &self,
        wanted: impl Fn(&T) -> bool,
        make: impl FnOnce() -> T,
    ) -> Lease<'_, T> {
        let mut items = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let item = match items.iter().position(wanted) {
            Some(i) => Some(items.swap_remove(i)),
            None => items.pop(),
        };
        drop(items);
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
    /// and patches of pseudo-random codes.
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

    /// Rows in the order a stream gives them, put back in raster order.
    fn raster(out: Vec<Vec<f32>>, late: usize) -> Vec<f32> {
        let h = out.len();
        out[h - late..]
            .iter()
            .chain(&out[..h - late])
            .flatten()
            .copied()
            .collect()
    }

    /// Every row through [`RowDequantizer`] on one thread.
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
        raster(out, dq.late_rows())
    }

    /// Every row through the two stages on two threads (a channel of blocks between them).
    fn two_threads(map: &HeightMap, edge: EdgeMode) -> Vec<f32> {
        let (w, h) = (map.width(), map.height());
        let dq = RowDequantizer::new(w, h, edge, CodeRule::Levels);
        let late = dq.late_rows();
        // Every buffer the stages take first from the stocks, full of junk.
        stock_junk(&dq, w);
        let (mut contour, mut smooth) = dq.into_stages().expect("a streamed map");
        let (send, receive) = std::sync::mpsc::sync_channel::<StartBlock>(1);
        let out = std::thread::scope(|scope| {
            let rows = scope.spawn(move || {
                let mut out = Vec::new();
                for block in receive {
                    smooth.push(block);
                    let mut r = Vec::new();
                    while smooth.pop_into(&mut r) {
                        out.push(std::mem::take(&mut r));
                    }
                }
                assert!(smooth.done());
                out
            });
            for row in map.data().chunks(w) {
                contour
                    .push(row, &mut |block| send.send(block).unwrap())
                    .unwrap();
            }
            drop(send);
            rows.join().unwrap()
        });
        assert_eq!(out.len(), h, "every row came out");
        raster(out, late)
    }

    fn first_difference(a: &[f32], b: &[f32]) -> Option<usize> {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .position(|(a, b)| a.to_bits() != b.to_bits())
    }

    /// Buffers full of [`Plain::JUNK`] in every stock, as many as it keeps ([`STOCK_CAP`]; more
    /// than a run takes: 10 to 11 blocks of codes, 8 to 9 of words, 7 to 8 of smoothed rows
    /// and of bands): a stage that read a value of a buffer before writing it would give
    /// other bits.
    fn stock_junk(dq: &RowDequantizer, w: usize) {
        fn junk<T: Plain>(stock: &Recycle<T>, k: usize, n: usize) {
            for _ in 0..k {
                let mut b = PageBuf::zeroed(n);
                b.fill(T::JUNK);
                stock.give(b);
            }
        }
        // The stages' stocks (the two stages share each kind's).
        junk(&dq.contour.codes.recycle, STOCK_CAP, BLOCK * w);
        junk(&dq.contour.d.recycle, STOCK_CAP, BLOCK * w);
        junk(&dq.smooth.smooth.recycle, STOCK_CAP, BLOCK * w);
        junk(&dq.smooth.bands, STOCK_CAP, BAND * w);
    }

    #[test]
    fn a_stock_gives_back_its_buffers_as_they_were_left() {
        let stock = Recycle::<u32>::default();
        let mut b = stock.take(10);
        b[3] = 7;
        stock.give(b);
        // Too small for 11: dropped, and a new one (zeros) made.
        assert_eq!(stock.take(11)[3], 0);
        let mut b = stock.take(10);
        b[3] = 7;
        stock.give(b);
        let again = stock.take(4);
        assert_eq!(
            (again.len(), again[3]),
            (4, 7),
            "the given-back buffer, stale"
        );
        for _ in 0..STOCK_CAP + 3 {
            stock.give(PageBuf::zeroed(1));
        }
        assert_eq!(stock.lock().len(), STOCK_CAP, "at most the cap kept");
    }

    #[test]
    fn the_streamed_stages_give_the_whole_maps_bits() {
        let sizes = [
            (23, 1300),
            (40, 801),
            (17, 2 * BLOCK + REACH + 5),
            (9, BLOCK),
            (12, BAND),
            (7, BAND + 1),
            (5, 3),
            (1, 200),
            (3, BAND - 1),
        ];
        // Terraces taller than the reach: the sweeps' distances are capped (a code a 700 rows,
        // a column of another code, a bump).
        let gentle = |w: usize, h: usize| {
            let data = (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let mut q = 80 + y / 700 + usize::from(x == w / 2);
                    if (900..905).contains(&y) && x < 3 {
                        q += 2;
                    }
                    q as f32 / 255.0
                })
                .collect();
            Grid::from_vec(w, h, data).unwrap()
        };
        let maps = sizes
            .iter()
            .map(|&(w, h)| codes_map(w, h, (w * h) as u32))
            .chain([gentle(11, 2600), gentle(6, 1500)]);
        for map in maps {
            let (w, h) = (map.width(), map.height());
            for edge in [EdgeMode::Wrap, EdgeMode::Clamp, EdgeMode::Mirror] {
                let whole = dequantize(&map, edge);
                let rows = streamed(&map, edge, CodeRule::Levels);
                let differ = first_difference(whole.data(), &rows);
                assert_eq!(differ, None, "{w} x {h} {edge}: first texel that differs");
                if !RowDequantizer::whole(w, h) {
                    let rows = two_threads(&map, edge);
                    let differ = first_difference(whole.data(), &rows);
                    assert_eq!(differ, None, "{w} x {h} {edge}, two threads");
                }
            }
        }
    }
}
