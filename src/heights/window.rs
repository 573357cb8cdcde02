//! A window of height rows for streaming: the kernel computes output rows `a..b` from height rows
//! `a - r .. b + r` (r = [`Stencil::row_radius`]) mapped through the edge mode, so a top-to-bottom
//! stream needs only a band of rows plus the few rows the edge mode brings in from far away: the
//! first rows (`wrap` at the bottom, `mirror` and `clamp` on maps shorter than the stencil). Under
//! `wrap` the top output rows also read the map's last rows, which a stream gives last: those
//! output rows are computed last ([`RowWindow::rows_computed_last`]), from the kept first rows and
//! the last rows still in the window.

use std::ops::Range;

use super::stencil::HeightRows;
use super::{EdgeMode, NormalOptions, Stencil};

/// Rows `lo..lo + rows/width` of a `width` x `height` map and its first rows: O(width x (band +
/// 4 r + 1)) floats, whatever the map's height.
///
/// Fill it in raster order with [`RowWindow::push_row`]; before computing output rows `band`,
/// [`RowWindow::release`] the rows no later band needs and push rows until
/// [`RowWindow::rows_needed`] are in. Output bands go top to bottom, except the first
/// [`RowWindow::rows_computed_last`] rows, which come after the last band.
#[derive(Debug)]
pub struct RowWindow {
    width: usize,
    height: usize,
    radius: usize,
    edge: EdgeMode,
    /// Rows `0..head_rows`, kept for the whole run.
    head: Vec<f32>,
    head_rows: usize,
    /// Rows `0..late` are pushed after row `height - 1` (a streamed dequantiser's first rows
    /// under `wrap`, [`RowWindow::with_late_rows`]); they live in the head only.
    late: usize,
    /// Rows `tail_start..height`, supplied up front by [`RowWindow::set_last_rows`] (`wrap`
    /// outputs that must be written top first); `tail_start == height` without them.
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
        let head_rows = match options.edge {
            // The bottom rows read rows 0..r through wrap; the top output rows, computed last,
            // read rows 0..=2r.
            EdgeMode::Wrap => 2 * radius + 1,
            EdgeMode::Clamp | EdgeMode::Mirror => radius,
        }
        .min(height);
        RowWindow {
            width,
            height,
            radius,
            edge: options.edge,
            head: vec![0.0; head_rows * width],
            head_rows,
            late: 0,
            tail: Vec::new(),
            tail_start: height,
            rows: Vec::new(),
            lo: 0,
            pushed: 0,
        }
    }

    /// The window of a stream whose first `late` rows come after all the others (under
    /// `wrap`, a streamed dequantiser's: [`crate::heights::dequantize::RowDequantizer`]): rows
    /// are pushed in the order `late..height`, then `0..late`. The output rows that read
    /// them are the first [`RowWindow::rows_computed_last`] (computed after every other) and the
    /// last `r`, which a stream computes last anyway. `late` is 0 under the other edge modes.
    pub fn with_late_rows(mut self, late: usize) -> RowWindow {
        assert!(
            late == 0 || self.edge == EdgeMode::Wrap,
            "late rows under wrap only"
        );
        assert!(late < self.height || late == 0, "late rows of the map");
        if late > 0 {
            self.late = late;
            self.lo = late;
            self.head_rows = (late + 2 * self.radius + 1).min(self.height);
            self.head = vec![0.0; self.head_rows * self.width];
        }
        self
    }

    /// How many of the first output rows of a `height`-row map under `options` a stream computes
    /// after all the others, when its first `late` rows come last ([`RowWindow::with_late_rows`]):
    /// under `wrap`, rows `0..r` read the map's last rows, and row `r` is kept with them (a PNG
    /// filters each row against the one above, and row r - 1 comes last), so `r + 1`, and the
    /// `late` rows before them; 0 for the other edge modes, and, without late rows, for a point
    /// stencil and for maps of at most `2 r + 1` rows (whose every row a band of them holds).
    pub fn rows_computed_last(height: usize, options: &NormalOptions, late: usize) -> usize {
        let r = options.filter.stencil().row_radius();
        match options.edge {
            EdgeMode::Wrap if late > 0 => (late + r + 1).min(height),
            EdgeMode::Wrap if r > 0 && height > 2 * r + 1 => r + 1,
            _ => 0,
        }
    }

    /// The last rows the top output rows read through `wrap`, beyond the kept first rows
    /// (empty for the other modes and short maps): what [`RowWindow::set_last_rows`] takes, for
    /// an output written strictly top first (then no row is computed last).
    pub fn last_rows(&self) -> Range<usize> {
        match self.edge {
            EdgeMode::Wrap => {
                self.height.saturating_sub(self.radius).max(self.head_rows)..self.height
            }
            EdgeMode::Clamp | EdgeMode::Mirror => self.height..self.height,
        }
    }

    /// Supplies the heights of [`RowWindow::last_rows`] (raster order) before the first band,
    /// so bands can go strictly top to bottom.
    pub fn set_last_rows(&mut self, heights: Vec<f32>) {
        assert_eq!(
            self.late, 0,
            "a stream with late rows computes its first rows last"
        );
        let rows = self.last_rows();
        assert_eq!(heights.len(), rows.len() * self.width, "last rows");
        self.tail_start = rows.start;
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
        let y = self.row_of_push(self.pushed);
        if y < self.head_rows {
            let w = self.width;
            self.head[y * w..(y + 1) * w].copy_from_slice(&self.rows[start..]);
        }
        if y < self.late {
            // A late row lives in the head only.
            self.rows.truncate(start);
        }
        self.pushed += 1;
        Ok(())
    }

    /// The map row of the `k`-th row pushed (rows `late..height`, then `0..late`).
    fn row_of_push(&self, k: usize) -> usize {
        let early = self.height - self.late;
        if k < early {
            self.late + k
        } else {
            k - early
        }
    }

    /// How many rows are pushed once map row `y` is.
    fn pushes_for(&self, y: usize) -> usize {
        if y >= self.late {
            y - self.late + 1
        } else {
            self.height - self.late + y + 1
        }
    }

    /// The row after the last window row pushed.
    fn window_end(&self) -> usize {
        self.late + self.pushed.min(self.height - self.late)
    }

    /// The smallest and largest row that output rows `band` read from the window (not from the
    /// kept first rows nor the last rows supplied up front), if any.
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
        if self.late > 0 {
            // The last push of any row the band reads (a late row: all of them).
            let r = self.radius as isize;
            return (band.start as isize - r..band.end as isize + r)
                .map(|i| self.edge.resolve(i, self.height))
                .filter(|&j| j < self.tail_start)
                .map(|j| self.pushes_for(j))
                .max()
                .unwrap_or(0)
                .max(if band.is_empty() {
                    0
                } else {
                    self.head_rows - self.late
                })
                .min(self.height);
        }
        let from_window = self.window_span(&band).map_or(0, |(_, hi)| hi + 1);
        // The first rows come through the window too.
        let head = if band.is_empty() { 0 } else { self.head_rows };
        from_window.max(head).min(self.height)
    }

    /// Drops the rows that output rows `band` and every later band do not read: the window
    /// rows below the band's lowest (bands move down, so that bound only grows; the rows computed
    /// last read only the first rows, kept, and the last ones, which no band before drops).
    pub fn release(&mut self, band: Range<usize>) {
        let Some((lo, _)) = self.window_span(&band) else {
            return;
        };
        let drop = lo.min(self.window_end()).saturating_sub(self.lo);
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
        if (self.lo..self.window_end()).contains(&y) {
            let i = (y - self.lo) * w;
            &self.rows[i..i + w]
        } else if y < self.head_rows {
            &self.head[y * w..(y + 1) * w]
        } else if y >= self.tail_start {
            let i = (y - self.tail_start) * w;
            &self.tail[i..i + w]
        } else {
            panic!(
                "height row {y} is not in the window (rows {}..{} held)",
                self.lo,
                self.window_end()
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::heights::Filter;

    /// A stream whose first `late` rows come last, driven as the streamed path drives it (the
    /// PNG writer's order: row `top - 1` alone, the bands from `top` down, then `0..top`): every
    /// row each band's stencil reads through `wrap` is held, with its own values (a row's
    /// heights are its index), and no row is pushed twice or left unpushed.
    #[test]
    fn late_rows_are_held_for_the_bands_that_read_them() {
        for filter in [Filter::Sobel, Filter::Central4, Filter::Central6] {
            for (height, late, band_rows) in [(60, 20, 7), (30, 20, 4), (200, 20, 64), (25, 3, 1)] {
                let options = NormalOptions {
                    filter,
                    edge: EdgeMode::Wrap,
                    ..NormalOptions::default()
                };
                let width = 3;
                let r = filter.stencil().row_radius() as isize;
                let mut window = RowWindow::new(width, height, &options).with_late_rows(late);
                let top = RowWindow::rows_computed_last(height, &options, late);
                assert!(top > late && top <= height, "{filter:?} {height}");
                let order = (late..height).chain(0..late);
                let mut pushes = order.clone();
                let mut bands: Vec<Range<usize>> = Vec::new();
                bands.push(top - 1..top);
                let mut a = top;
                while a < height {
                    bands.push(a..(a + band_rows).min(height));
                    a += band_rows;
                }
                bands.push(0..top - 1);
                for band in bands {
                    window.release(band.clone());
                    let needed = window.rows_needed(band.clone());
                    while window.pushed() < needed {
                        let y = pushes.next().expect("a row to push");
                        window
                            .push_row(|v| {
                                v.extend(std::iter::repeat_n(y as f32, width));
                                Ok::<(), ()>(())
                            })
                            .unwrap();
                    }
                    for y in band.start as isize - r..band.end as isize + r {
                        let j = EdgeMode::Wrap.resolve(y, height);
                        assert_eq!(
                            window.row(j),
                            &[j as f32; 3][..],
                            "{filter:?} {height}: row {j}"
                        );
                    }
                }
                assert_eq!(
                    window.pushed(),
                    height,
                    "{filter:?} {height}: every row pushed once"
                );
                assert!(pushes.next().is_none());
            }
        }
    }
}
