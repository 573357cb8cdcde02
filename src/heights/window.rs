//! A window of height rows for streaming: the kernel computes output rows `a..b` from height rows
//! `a - r .. b + r` (r = [`Stencil::row_radius`]) mapped through the edge mode, so a top-to-bottom
//! stream needs only a band of rows plus the few rows the edge mode brings in from far away: the
//! first r rows (`wrap` at the bottom, `mirror` and `clamp` on maps shorter than the stencil) and,
//! for `wrap`, the last r rows (at the top, before the stream gets there).

use std::ops::Range;

use super::stencil::HeightRows;
use super::{EdgeMode, NormalOptions, Stencil};

/// Rows `lo..lo + rows/width` of a `width` x `height` map, the first rows, and (for `wrap`) the
/// last rows: O(width x (band + 4 r)) floats, whatever the map's height.
///
/// Fill it in raster order with [`RowWindow::push_row`]; before computing output rows `band`,
/// [`RowWindow::release`] the rows no later band needs and push rows until
/// [`RowWindow::rows_needed`] are in.
#[derive(Debug)]
pub struct RowWindow {
    width: usize,
    height: usize,
    radius: usize,
    edge: EdgeMode,
    /// Rows `0..head_rows`, kept for the whole run.
    head: Vec<f32>,
    head_rows: usize,
    /// `wrap` only: rows `tail_start..height`, supplied up front by [`RowWindow::set_tail`].
    tail: Vec<f32>,
    tail_start: usize,
    /// Rows `lo..pushed`, contiguous.
    rows: Vec<f32>,
    lo: usize,
    pushed: usize,
}

impl RowWindow {
    /// An empty window for a `width` x `height` map under `options` (its filter's radius and its
    /// edge mode).
    pub fn new(width: usize, height: usize, options: &NormalOptions) -> RowWindow {
        let radius = options.filter.stencil().row_radius();
        let head_rows = radius.min(height);
        let tail_start = match options.edge {
            // Rows the top of the map reads from its bottom, beyond the head.
            EdgeMode::Wrap => height.saturating_sub(radius).max(head_rows),
            EdgeMode::Clamp | EdgeMode::Mirror => height,
        };
        RowWindow {
            width,
            height,
            radius,
            edge: options.edge,
            head: Vec::with_capacity(head_rows * width),
            head_rows,
            tail: Vec::new(),
            tail_start,
            rows: Vec::new(),
            lo: 0,
            pushed: 0,
        }
    }

    /// The rows that must be supplied with [`RowWindow::set_tail`] before the first band, because
    /// the top rows read them through `wrap` (empty for the other modes and short maps).
    pub fn tail_rows(&self) -> Range<usize> {
        self.tail_start..self.height
    }

    /// Supplies the heights of [`RowWindow::tail_rows`], in raster order.
    pub fn set_tail(&mut self, heights: Vec<f32>) {
        assert_eq!(
            heights.len(),
            self.tail_rows().len() * self.width,
            "tail rows"
        );
        self.tail = heights;
    }

    /// Rows pushed so far.
    pub fn pushed(&self) -> usize {
        self.pushed
    }

    /// Appends the next row: `fill` must append exactly `width` heights to the vector it gets.
    pub fn push_row<E>(
        &mut self,
        fill: impl FnOnce(&mut Vec<f32>) -> Result<(), E>,
    ) -> Result<(), E> {
        let start = self.rows.len();
        fill(&mut self.rows)?;
        assert_eq!(
            self.rows.len() - start,
            self.width,
            "a row is `width` heights"
        );
        if self.pushed < self.head_rows {
            self.head.extend_from_slice(&self.rows[start..]);
        }
        self.pushed += 1;
        Ok(())
    }

    /// The smallest and largest row that output rows `band` read from the window (not from the
    /// kept first or last rows), if any.
    fn window_span(&self, band: &Range<usize>) -> Option<(usize, usize)> {
        let r = self.radius as isize;
        let (first, last) = (band.start as isize - r, band.end as isize + r);
        (first..last)
            .map(|i| self.edge.resolve(i, self.height))
            .filter(|&j| j >= self.head_rows && j < self.tail_start)
            .fold(None, |span, j| match span {
                None => Some((j, j)),
                Some((lo, hi)) => Some((lo.min(j), hi.max(j))),
            })
    }

    /// How many rows must have been pushed before output rows `band` can be computed.
    pub fn rows_needed(&self, band: Range<usize>) -> usize {
        let from_window = self.window_span(&band).map_or(0, |(_, hi)| hi + 1);
        // The first rows come through the window too.
        let head = if band.is_empty() { 0 } else { self.head_rows };
        from_window.max(head).min(self.height)
    }

    /// Drops the rows that output rows `band` and every later band do not read: the window
    /// rows below the band's lowest (in-range bands move down, so that bound only grows).
    pub fn release(&mut self, band: Range<usize>) {
        let Some((lo, _)) = self.window_span(&band) else {
            return;
        };
        let drop = lo.min(self.pushed).saturating_sub(self.lo);
        if drop > 0 {
            self.rows.drain(..drop * self.width);
            self.lo += drop;
        }
    }

    /// Whether the window was made for a stencil of this reach and this edge mode.
    pub(super) fn fits(&self, stencil: &Stencil, edge: EdgeMode) -> bool {
        stencil.row_radius() <= self.radius && edge == self.edge
    }
}

impl HeightRows for RowWindow {
    #[inline]
    fn width(&self) -> usize {
        self.width
    }
    #[inline]
    fn height(&self) -> usize {
        self.height
    }
    #[inline]
    fn row(&self, y: usize) -> &[f32] {
        let w = self.width;
        if (self.lo..self.pushed).contains(&y) {
            let i = (y - self.lo) * w;
            &self.rows[i..i + w]
        } else if y < self.head_rows {
            &self.head[y * w..(y + 1) * w]
        } else if y >= self.tail_start && !self.tail.is_empty() {
            let i = (y - self.tail_start) * w;
            &self.tail[i..i + w]
        } else {
            panic!(
                "height row {y} is not in the window (rows {}..{} held)",
                self.lo, self.pushed
            )
        }
    }
}
