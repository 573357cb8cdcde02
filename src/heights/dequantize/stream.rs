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
struct Rolling<T> {
    w: usize,
    lo: usize,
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
            data: Vec::new(),
            head: vec![T::default(); head_rows * w],
            head_rows,
        }
    }

    /// The row after the last pushed.
    fn end(&self) -> usize {
        self.lo + self.data.len() / self.w.max(1)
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
            &self.data[(a - self.lo) * w..(b - self.lo) * w]
        } else {
            assert!(b <= self.head_rows, "rows {a}..{b} are held");
            &self.head[a * w..b * w]
        }
    }

    fn row(&self, y: usize) -> &[T] {
        self.rows(y, y + 1)
    }

    fn row_mut(&mut self, y: usize) -> &mut [T] {
        let w = self.w;
        let i = (y - self.lo) * w;
        &mut self.data[i..i + w]
    }

    /// Forgets the rows below `y` (the head stays).
    fn drop_below(&mut self, y: usize) {
        let n = y.min(self.end()).saturating_sub(self.lo);
        if n > 0 {
            self.data.drain(..n * self.w);
            self.lo += n;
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
    /// The rows' and the sweep down's distances of the rows whose start is not computed yet.
    d: Rolling<u32>,
    /// The sweep down's state at the last row swept.
    down: Vec<u32>,
    /// Rows pushed, not yet swept along the row (a chunk of `LANES` goes at once).
    swept: usize,
    row_scratch: RowScratch<u8>,
    start: Rolling<f32>,
    smooth: Rolling<f32>,
    smooth_scratch: SmoothScratch,
    rings: Rings,
    /// The next row to smooth and to solve (rows below `late` wait for the end under `wrap`).
    next_smooth: usize,
    next_final: usize,
    ready: VecDeque<Vec<f32>>,
    /// Under `wrap`: whether the first smoothed rows and the first output rows are done.
    late_smoothed: bool,
    late_done: bool,
    /// Maps too short to stream: every row, dequantised whole at the end.
    whole: Option<Vec<f32>>,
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
            d: Rolling::new(width, 0, 0),
            down: vec![pack(FAR, FAR); width],
            swept: 0,
            row_scratch: RowScratch::default(),
            start: Rolling::new(width, 0, head),
            smooth: Rolling::new(width, if wrap { smoother.m_all } else { 0 }, head),
            smooth_scratch: smoother.scratch(),
            rings: Rings::new(width, iterations.max(1)),
            next_smooth: if wrap { smoother.m_all } else { 0 },
            next_final: late,
            smoother,
            ready: VecDeque::new(),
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
        if self.pushed - self.swept == LANES || self.pushed == self.h {
            self.sweep_rows();
        }
        self.advance();
        Ok(())
    }

    /// The next dequantised row, if one is ready.
    pub fn pop(&mut self) -> Option<Vec<f32>> {
        self.ready.pop_front()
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
        for row in out.data().chunks(self.w.max(1)) {
            self.ready.push_back(row.to_vec());
        }
        Ok(())
    }

    /// The row sweeps and the sweep down of the rows pushed since the last call.
    fn sweep_rows(&mut self) {
        let (w, a, b) = (self.w, self.swept, self.pushed);
        let mut d = vec![std::mem::MaybeUninit::<u32>::uninit(); (b - a) * w];
        let rows = <u8 as Code>::ROWS;
        rows(
            self.isa,
            &mut d,
            self.codes.rows(a, b),
            w,
            &mut self.row_scratch,
        );
        // SAFETY: the row sweeps write every word of their rows.
        let d: Vec<u32> = d.into_iter().map(|v| unsafe { v.assume_init() }).collect();
        for (y, mut row) in (a..b).zip(d.chunks(w).map(<[u32]>::to_vec)) {
            if y > 0 {
                let (prev, cur) = (self.codes.row(y - 1), self.codes.row(y));
                down_row_u8(self.isa, &mut self.down, prev, cur, &mut row);
            }
            self.d.push(&row);
        }
        self.swept = b;
    }

    /// Everything the rows pushed so far allow: start blocks, smoothed rows, solved rows.
    fn advance(&mut self) {
        let (h, m, reach) = (self.h, self.smoother.m_all, self.solve_reach);
        let wrap = self.edge == EdgeMode::Wrap;
        // Start blocks: rows s0..s1 are final once the rows REACH below them are swept.
        loop {
            let s0 = self.start.end();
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
        let started = self.start.end();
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
        self.start.drop_below(self.next_smooth.saturating_sub(m));
        self.smooth
            .drop_below(self.next_final.saturating_sub(reach));
    }

    /// The start of rows `s0..s1` (a block): the sweep up from row `e` (REACH rows below, or the
    /// map's last), the block's rows finished on the way (`finish_row`, which caps every
    /// distance at the reach), then their words become the start's rows.
    fn start_block(&mut self, s0: usize, s1: usize, e: usize) {
        let mut state = vec![pack(FAR, FAR); self.w];
        let finish = <u8 as Code>::FINISH;
        for y in (s0..=e).rev() {
            if y < e {
                up_row_u8(
                    self.isa,
                    &mut state,
                    self.codes.row(y + 1),
                    self.codes.row(y),
                );
            }
            if y < s1 {
                finish(self.isa, &state, self.d.row_mut(y), self.codes.row(y));
            }
        }
        for y in s0..s1 {
            let row: Vec<f32> = self.d.row(y).iter().map(|&v| f32::from_bits(v)).collect();
            self.start.push(&row);
        }
        self.d.drop_below(s1);
    }

    /// Smooths rows `r0..r1` of the start into the smoothed plane, in bands (the first rows
    /// under wrap go to its head, the others are pushed in order).
    fn smooth_rows(&mut self, r0: usize, r1: usize) {
        let w = self.w;
        let mut a = r0;
        while a < r1 {
            let b = (a + SMOOTH_BAND).min(r1);
            let win = self.smoother.window(a, b, self.h);
            let mut halo = Vec::with_capacity(((win.b - win.a) as usize) * w);
            for v in (win.a..win.r0).chain(win.r1..win.b) {
                halo.extend_from_slice(self.start.row(win.row(v)));
            }
            let mut xb = self.start.rows(a, b).to_vec();
            let codes = self.codes.rows(a, b);
            self.smoother
                .band(&mut self.smooth_scratch, &win, &mut xb, &halo, |y| {
                    (Bounds::Codes(codes), (y as usize - a) * w)
                });
            for (y, row) in (a..b).zip(xb.chunks(w)) {
                if y < self.smooth.lo {
                    self.smooth.put_head(y, row);
                } else {
                    self.smooth.push(row);
                }
            }
            a = b;
        }
    }

    /// Solves rows `r0..r1` from the smoothed plane, in bands, and queues them.
    fn solve_rows(&mut self, r0: usize, r1: usize) {
        let (w, h) = (self.w, self.h);
        let depth = self.tuning.iterations_at(0);
        let mut a = r0;
        while a < r1 {
            let b = (a + BAND_ROWS).min(r1);
            let mut xb = self.smooth.rows(a, b).to_vec();
            if depth > 0 {
                let win = Window::new(a, b, h, depth, self.edge);
                let mut halo = Vec::with_capacity(((win.b - win.a) as usize) * w);
                for v in (win.a..win.r0).chain(win.r1..win.b) {
                    halo.extend_from_slice(self.smooth.row(win.row(v)));
                }
                let mut codes = Vec::with_capacity(((win.b - win.a) as usize) * w);
                for v in win.a..win.b {
                    codes.extend_from_slice(self.codes.row(win.row(v)));
                }
                let step = Step {
                    w,
                    h,
                    edge: self.edge,
                    bounds: Bounds::Codes(&codes),
                    tuning: &self.tuning,
                    tau: step_size(&self.tuning),
                    k0: 0,
                    depth,
                    isa: self.isa,
                    code_rows: CodeRows::Window,
                };
                step.advance_band(&win, &mut xb, None, &halo, &mut self.rings);
            }
            self.ready.extend(xb.chunks(w.max(1)).map(<[f32]>::to_vec));
            a = b;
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
            while let Some(r) = dq.pop() {
                assert_eq!(r.len(), w);
                out.push(r);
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
