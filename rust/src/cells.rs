//! The broadphase of the neighbour search: every pair of points closer than a cutoff c, found by
//! binning the points into cubic cells of side h = c (1 + 2^-20) and testing each point against the
//! points of its own cell and of the adjacent cells only.
//!
//! A pair closer than c differs by less than c in every coordinate, so its cells differ by at most
//! one in every coordinate: cell k = floor((p_k - lo_k) / h), and the margin of h over c covers the
//! rounding of that quotient for quotients up to about 1e9. Cells beyond 2^30 in a coordinate are
//! merged into the last one, which only adds candidates (the exact test |p_i - p_j| < c decides).
//!
//! The points are sorted by (cell, index), so a cell is a run of the sorted array and the cells of
//! one "row" (fixed leading coordinates, the last one varying) are contiguous. Each cell is paired
//! with the forward half of its 3^D - 1 neighbours (those after it in that order): 4 cells in 2-D,
//! 13 in 3-D, found through one cursor per row that only moves forward. Time O(N log N) for the
//! sort and O(N) for the rest; memory one (cell, index) entry per point, reserved fallibly.

use crate::error::{reserve, Error, Result};
use nalgebra::SVector;
use rayon::prelude::*;

/// h = c (1 + MARGIN): room for the rounding of (p - lo) / h.
const MARGIN: f64 = 1.0 / (1u64 << 20) as f64;
/// The largest cell coordinate; farther points share it.
const LAST_CELL: f64 = (1u64 << 30) as f64;

/// Pushes every pair (i < j) with |p_i - p_j| < `cutoff` onto `out`, each once, in an order that
/// depends only on the points.
pub fn candidate_pairs<const D: usize>(
    points: &[SVector<f64, D>],
    cutoff: f64,
    out: &mut Vec<(u32, u32)>,
) -> Result<()> {
    if points.len() < 2 {
        return Ok(());
    }
    let binned = binned(points, cutoff)?;
    let rows = forward_rows::<D>();
    let mut cursors = vec![0usize; rows.len()];
    let cutoff2 = cutoff * cutoff;
    let mut pairs = Pairs { points, cutoff2, out, failed: false };
    let mut start = 0;
    while start < binned.len() {
        let cell = binned[start].0;
        let end = start + binned[start..].iter().take_while(|(c, _)| *c == cell).count();
        let run = &binned[start..end];
        for (a, &(_, i)) in run.iter().enumerate() {
            for &(_, j) in &run[a + 1..] {
                pairs.test(i, j);
            }
        }
        for (row, cursor) in rows.iter().zip(cursors.iter_mut()) {
            let Some((first, last)) = row.cells(&cell) else { continue };
            while *cursor < binned.len() && binned[*cursor].0 < first {
                *cursor += 1;
            }
            for &(other, j) in &binned[*cursor..] {
                if other > last {
                    break;
                }
                for &(_, i) in run {
                    pairs.test(i, j);
                }
            }
        }
        start = end;
    }
    if pairs.failed {
        let bytes = 2 * pairs.out.len() * std::mem::size_of::<(u32, u32)>();
        return Err(Error::OutOfMemory { what: "the broadphase's pair list".into(), bytes });
    }
    Ok(())
}

/// The points' indices in (cell, index) order for cells of side c (1 + 2^-20): points near in space
/// are near in this order (the engine renumbers its agents by it, for locality).
pub fn cell_order<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Result<Vec<u32>> {
    let binned = binned(points, cutoff)?;
    let mut order = Vec::new();
    reserve("the agents' cell order", &mut order, points.len())?;
    order.extend(binned.iter().map(|&(_, i)| i));
    Ok(order)
}

/// (cell, index) of every point, sorted.
fn binned<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Result<Vec<([u32; D], u32)>> {
    let side = cutoff * (1.0 + MARGIN);
    let mut lo = SVector::<f64, D>::repeat(f64::INFINITY);
    for p in points {
        lo = lo.zip_map(p, f64::min);
    }
    // A NaN coordinate (or all of them) lands in cell 0 and fails every distance test.
    let cell_of = |p: &SVector<f64, D>| -> [u32; D] {
        std::array::from_fn(|k| ((p[k] - lo[k]) / side).floor().clamp(0.0, LAST_CELL) as u32)
    };
    let mut binned: Vec<([u32; D], u32)> = Vec::new();
    reserve("the broadphase's cells", &mut binned, points.len())?;
    binned.extend(points.iter().enumerate().map(|(i, p)| (cell_of(p), i as u32)));
    binned.par_sort_unstable();
    Ok(binned)
}

/// The pair list being filled: the exact distance test, then a fallible push.
struct Pairs<'a, const D: usize> {
    points: &'a [SVector<f64, D>],
    cutoff2: f64,
    out: &'a mut Vec<(u32, u32)>,
    failed: bool,
}

impl<const D: usize> Pairs<'_, D> {
    #[inline(always)]
    fn test(&mut self, i: u32, j: u32) {
        // A NaN distance is not below the cutoff: such a pair is left out.
        let q = (self.points[i as usize] - self.points[j as usize]).norm_squared();
        if self.failed || !(q < self.cutoff2) {
            return;
        }
        if self.out.len() == self.out.capacity() && self.out.try_reserve(self.out.len().max(4096)).is_err() {
            self.failed = true;
            return;
        }
        self.out.push((i.min(j), i.max(j)));
    }
}

/// A row of neighbour cells: the leading coordinates offset by `lead`, the last one from
/// `last_from` to +1 around the cell's.
struct Row<const D: usize> {
    lead: [i64; D],
    last_from: i64,
}

impl<const D: usize> Row<D> {
    /// The first and last neighbour cell of `cell` in this row, or None when the row is below 0.
    fn cells(&self, cell: &[u32; D]) -> Option<([u32; D], [u32; D])> {
        let mut first = [0u32; D];
        let mut last = [0u32; D];
        for k in 0..D - 1 {
            let c = cell[k] as i64 + self.lead[k];
            if c < 0 {
                return None;
            }
            (first[k], last[k]) = (c as u32, c as u32);
        }
        let c = cell[D - 1] as i64;
        first[D - 1] = (c + self.last_from).max(0) as u32;
        last[D - 1] = (c + 1) as u32;
        Some((first, last))
    }
}

/// The rows holding the neighbours after a cell in (cell, index) order: its own row from the next
/// cell on, and every row whose leading offset is lexicographically positive, whole (3 cells).
fn forward_rows<const D: usize>() -> Vec<Row<D>> {
    let mut rows = vec![Row { lead: [0; D], last_from: 1 }];
    let leads = 3usize.pow(D as u32 - 1);
    for code in 0..leads {
        let mut lead = [0i64; D];
        let mut rest = code;
        for k in (0..D - 1).rev() {
            lead[k] = (rest % 3) as i64 - 1;
            rest /= 3;
        }
        if lead.iter().find(|&&o| o != 0).is_some_and(|&o| o > 0) {
            rows.push(Row { lead, last_from: -1 });
        }
    }
    rows
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::{Vector2, Vector3};

    /// Points from a small LCG in a box of the given sides (no rand dependency).
    pub(crate) fn cloud<const D: usize>(n: usize, seed: u64, sides: [f64; D]) -> Vec<SVector<f64, D>> {
        let mut s = seed;
        let mut next = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| SVector::from_fn(|k, _| sides[k] * next())).collect()
    }

    /// Every pair closer than `cutoff`, by testing them all.
    pub(crate) fn brute<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Vec<(u32, u32)> {
        let mut out = vec![];
        for i in 0..points.len() {
            for j in i + 1..points.len() {
                if (points[i] - points[j]).norm() < cutoff {
                    out.push((i as u32, j as u32));
                }
            }
        }
        out
    }

    fn found<const D: usize>(points: &[SVector<f64, D>], cutoff: f64) -> Vec<(u32, u32)> {
        let mut out = vec![];
        candidate_pairs(points, cutoff, &mut out).unwrap();
        out.sort_unstable();
        out
    }

    #[test]
    fn finds_exactly_the_brute_force_pairs_in_2d_and_3d() {
        for seed in 0..4 {
            let flat = cloud(700, seed, [30.0, 12.0]);
            assert_eq!(found(&flat, 1.0), brute(&flat, 1.0));
            assert!(!brute(&flat, 1.0).is_empty());
            let solid = cloud(700, seed, [9.0, 7.0, 5.0]);
            assert_eq!(found(&solid, 1.3), brute(&solid, 1.3));
            assert!(!brute(&solid, 1.3).is_empty());
        }
    }

    #[test]
    fn pairs_at_the_cutoff_and_across_cell_borders() {
        // A lattice of spacing exactly the cutoff: every lattice pair is at distance = c (left out),
        // and nudged copies sit just inside c across cell borders.
        let mut points = vec![];
        for i in 0..12 {
            for j in 0..12 {
                points.push(Vector2::new(i as f64, j as f64));
                points.push(Vector2::new(i as f64 + 1.0 - 1e-12, j as f64 + 1e-12));
            }
        }
        assert_eq!(found(&points, 1.0), brute(&points, 1.0));
        let far: Vec<_> = points.iter().map(|p| p * 1.0 + Vector2::new(1e6, -3e7)).collect();
        assert_eq!(found(&far, 1.0), brute(&far, 1.0));
    }

    #[test]
    fn a_huge_span_merges_far_cells_without_missing_pairs() {
        let mut points = cloud(300, 9, [5.0, 5.0, 5.0]);
        points.extend(cloud(300, 10, [5.0, 5.0, 5.0]).into_iter().map(|p| p + Vector3::new(1e15, 0.0, -1e13)));
        points.push(Vector3::new(f64::MAX, 0.0, 0.0));
        points.push(Vector3::new(-f64::MAX, 0.0, 0.0));
        assert_eq!(found(&points, 1.0), brute(&points, 1.0));
    }

    #[test]
    fn duplicates_few_points_and_nan_coordinates() {
        let same = vec![Vector2::new(0.5, 0.5); 5];
        assert_eq!(found(&same, 1.0).len(), 10);
        assert!(found(&[Vector2::new(0.0, 0.0)], 1.0).is_empty());
        assert!(found::<2>(&[], 1.0).is_empty());
        let with_nan = vec![Vector2::new(0.0, 0.0), Vector2::new(f64::NAN, 0.1), Vector2::new(0.2, 0.0)];
        assert_eq!(found(&with_nan, 1.0), vec![(0, 2)]);
    }

    #[test]
    fn the_order_of_the_pairs_depends_only_on_the_points() {
        let points = cloud(2000, 3, [20.0, 20.0]);
        let (mut a, mut b) = (vec![], vec![]);
        candidate_pairs(&points, 1.0, &mut a).unwrap();
        candidate_pairs(&points, 1.0, &mut b).unwrap();
        assert_eq!(a, b);
        let order = cell_order(&points, 1.0).unwrap();
        // The cell order is a permutation that walks the cells in (cell, index) order.
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..2000).collect::<Vec<u32>>());
        let lo = points.iter().fold(Vector2::repeat(f64::INFINITY), |lo, p| lo.zip_map(p, f64::min));
        let cell = |i: u32| ((points[i as usize] - lo) / (1.0 + MARGIN)).map(|c| c.floor() as i64);
        assert!(order.windows(2).all(|w| {
            let (a, b) = (cell(w[0]), cell(w[1]));
            (a[0], a[1], w[0]) < (b[0], b[1], w[1])
        }));
    }
}
