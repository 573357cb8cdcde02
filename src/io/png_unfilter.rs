//! Reconstruction of filtered PNG rows (filter method 0), bumpbake's own: the five filter types
//! of the PNG specification (W3C PNG, Third Edition, section 9 "Filtering", 9.2 "Filter types
//! for filter method 0"), for whole bytes a pixel (8 and 16-bit samples, 1 to 8 bytes a pixel).
//!
//! With x the byte being reconstructed, a the byte `bpp` to its left, b the byte above and c
//! the byte above a (each 0 outside the image: left of the first pixel, or above the first row),
//! and all sums modulo 256:
//!
//! | type | name | Recon(x) |
//! | --- | --- | --- |
//! | 0 | None | Filt(x) |
//! | 1 | Sub | Filt(x) + Recon(a) |
//! | 2 | Up | Filt(x) + Recon(b) |
//! | 3 | Average | Filt(x) + floor((Recon(a) + Recon(b)) / 2) |
//! | 4 | Paeth | Filt(x) + PaethPredictor(Recon(a), Recon(b), Recon(c)) |
//!
//! PaethPredictor(a, b, c): p = a + b - c, pa = |p - a|, pb = |p - b|, pc = |p - c|; a if
//! pa <= pb and pa <= pc, else b if pb <= pc, else c (specification, 9.4).
//!
//! Sub and Paeth carry a dependency from each pixel to the next, so a row is a chain of
//! `bpp` interleaved byte lanes; Paeth's predictor is the long link. It is computed here without
//! branches (the comparisons select), with pa = |b - c| and the part of pc that does not depend
//! on a taken out of the chain.

/// The filter type byte of a row that is not 0 to 4 (the specification defines no other).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct UnknownFilter(pub(super) u8);

/// Reconstructs `row` (filtered bytes, without the filter type byte) in place, `prior` being the
/// reconstructed row above (all zeros above the first row; as long as `row`), with `bpp` bytes
/// a pixel (1 to 8; `row.len()` a multiple of it).
pub(super) fn unfilter_row(
    filter: u8,
    bpp: usize,
    prior: &[u8],
    row: &mut [u8],
) -> Result<(), UnknownFilter> {
    debug_assert_eq!(prior.len(), row.len());
    debug_assert!((1..=8).contains(&bpp) && row.len().is_multiple_of(bpp));
    match filter {
        0 => {}
        1 => {
            for i in bpp..row.len() {
                row[i] = row[i].wrapping_add(row[i - bpp]);
            }
        }
        2 => {
            for (x, &b) in row.iter_mut().zip(prior) {
                *x = x.wrapping_add(b);
            }
        }
        3 => {
            let first = bpp.min(row.len());
            for (x, &b) in row[..first].iter_mut().zip(prior) {
                *x = x.wrapping_add(b >> 1);
            }
            for i in first..row.len() {
                let mean = (u16::from(row[i - bpp]) + u16::from(prior[i])) >> 1;
                row[i] = row[i].wrapping_add(mean as u8);
            }
        }
        4 => match bpp {
            1 => paeth_row::<1>(prior, row),
            2 => paeth_row::<2>(prior, row),
            3 => paeth_row::<3>(prior, row),
            4 => paeth_row::<4>(prior, row),
            6 => paeth_row::<6>(prior, row),
            8 => paeth_row::<8>(prior, row),
            _ => paeth_row_any(bpp, prior, row),
        },
        other => return Err(UnknownFilter(other)),
    }
    Ok(())
}

/// PaethPredictor(a, b, c) (specification, 9.4) without branches: the comparisons become
/// all-ones or all-zeros masks that select, so noise (where the choice is random) costs what a
/// smooth map costs. pa = |b - c| and b - 2c do not depend on a, the byte just reconstructed,
/// so only pb = |a - c|, pc = |a + (b - 2c)|, the comparisons and the two selections are on the
/// chain from one pixel to the next. Measured on 2048 rows of 8192 random bytes (2 bytes a
/// pixel, CPU time of the thread): 3.0 ns a byte, against 3.4 with `if`s and `&&`, which the
/// compiler turned into branches.
#[inline(always)]
fn paeth_predictor(a: u8, b: u8, c: u8) -> u8 {
    let (a, b, c) = (i32::from(a), i32::from(b), i32::from(c));
    let pa = (b - c).abs();
    let pb = (a - c).abs();
    let pc = (a + (b - 2 * c)).abs();
    let take_b = -i32::from(pb <= pc);
    let b_or_c = (b & take_b) | (c & !take_b);
    let take_a = -i32::from((pa <= pb) & (pa <= pc));
    ((a & take_a) | (b_or_c & !take_a)) as u8
}

/// Paeth with `BPP` bytes a pixel known at compile time: the `BPP` lanes' a and c live in
/// registers.
#[inline(always)]
fn paeth_row<const BPP: usize>(prior: &[u8], row: &mut [u8]) {
    if row.len() < BPP {
        return;
    }
    // The first pixel: a = c = 0, so p = b and the predictor is b (pb = 0 is the least, and
    // pa = pc = b ties with it only when b = 0 = a).
    let (head, rest) = row.split_at_mut(BPP);
    let (prior_head, prior_rest) = prior.split_at(BPP);
    let mut a = [0u8; BPP];
    let mut c = [0u8; BPP];
    for k in 0..BPP {
        head[k] = head[k].wrapping_add(prior_head[k]);
        a[k] = head[k];
        c[k] = prior_head[k];
    }
    for (x, b) in rest.chunks_exact_mut(BPP).zip(prior_rest.chunks_exact(BPP)) {
        for k in 0..BPP {
            let v = x[k].wrapping_add(paeth_predictor(a[k], b[k], c[k]));
            x[k] = v;
            a[k] = v;
            c[k] = b[k];
        }
    }
}

/// Paeth for any `bpp` (not reached for whole-byte pixels, which are 1, 2, 3, 4, 6 or 8 bytes).
fn paeth_row_any(bpp: usize, prior: &[u8], row: &mut [u8]) {
    for i in 0..row.len() {
        let (a, c) = if i >= bpp {
            (row[i - bpp], prior[i - bpp])
        } else {
            (0, 0)
        };
        row[i] = row[i].wrapping_add(paeth_predictor(a, prior[i], c));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The specification's predictor, as written there (9.4), with its branches.
    fn paeth_reference(a: u8, b: u8, c: u8) -> u8 {
        let (ia, ib, ic) = (i32::from(a), i32::from(b), i32::from(c));
        let p = ia + ib - ic;
        let (pa, pb, pc) = ((p - ia).abs(), (p - ib).abs(), (p - ic).abs());
        if pa <= pb && pa <= pc {
            a
        } else if pb <= pc {
            b
        } else {
            c
        }
    }

    #[test]
    fn the_branch_free_predictor_is_the_specifications_on_every_input() {
        for a in 0..=255u8 {
            for b in 0..=255u8 {
                for c in 0..=255u8 {
                    assert_eq!(paeth_predictor(a, b, c), paeth_reference(a, b, c));
                }
            }
        }
    }

    /// Reconstruction straight from the table in the module's documentation, byte by byte.
    fn unfilter_reference(filter: u8, bpp: usize, prior: &[u8], row: &mut [u8]) {
        for i in 0..row.len() {
            let a = if i >= bpp { row[i - bpp] } else { 0 };
            let b = prior[i];
            let c = if i >= bpp { prior[i - bpp] } else { 0 };
            let predictor = match filter {
                0 => 0,
                1 => a,
                2 => b,
                3 => ((u16::from(a) + u16::from(b)) / 2) as u8,
                _ => paeth_reference(a, b, c),
            };
            row[i] = row[i].wrapping_add(predictor);
        }
    }

    #[test]
    fn every_filter_and_pixel_size_matches_the_reference_reconstruction() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 24) as u8
        };
        for bpp in [1, 2, 3, 4, 6, 8, 5] {
            for pixels in [0, 1, 2, 3, 7, 64, 333] {
                let n = pixels * bpp;
                for filter in 0..5u8 {
                    let prior: Vec<u8> = (0..n).map(|_| next()).collect();
                    let filtered: Vec<u8> = (0..n).map(|_| next()).collect();
                    let mut fast = filtered.clone();
                    unfilter_row(filter, bpp, &prior, &mut fast).unwrap();
                    let mut slow = filtered.clone();
                    unfilter_reference(filter, bpp, &prior, &mut slow);
                    assert_eq!(
                        fast, slow,
                        "filter {filter}, {bpp} bytes a pixel, {pixels} px"
                    );
                }
            }
        }
    }

    #[test]
    fn a_filter_type_above_4_is_refused() {
        let mut row = [1u8, 2];
        assert_eq!(unfilter_row(5, 1, &[0, 0], &mut row), Err(UnknownFilter(5)));
        assert_eq!(
            unfilter_row(255, 2, &[0, 0], &mut row),
            Err(UnknownFilter(255))
        );
    }
}
