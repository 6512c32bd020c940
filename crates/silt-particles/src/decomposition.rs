//! A domain split into slabs along x, for a run over several processes (issue 17): where the
//! slabs' borders lie, which columns of the neighbour grid each slab copies from its neighbours
//! (its halo), and to which slab a particle belongs.
//!
//! Borders lie on the column borders of the neighbour grid (`NeighbourSearch`, whose cells are
//! one search radius r_e + skin wide and numbered column by column), so that:
//! - a particle's neighbours are in its own column or the two beside it: a halo one column wide
//!   on each side holds every neighbour a slab's particles can have;
//! - a slab's particles are a contiguous range of the grid's column order, and the sums taken
//!   column by column (`CellOrder`) split between slabs without changing, so that a run gives
//!   the same bits on any number of slabs.
//!
//! Everything here is integer arithmetic on columns and particle counts: every process computes
//! the same borders from the same counts.

use std::ops::Range;

/// Why a domain cannot be split as asked.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecompositionError {
    /// Fewer columns than the slabs need (each at least `min_columns` wide).
    #[error(
        "{n_slabs} slabs of at least {min_columns} columns need {needed} columns of the neighbour grid, \
         but the domain has {n_columns}: run on fewer processes or on a longer domain"
    )]
    TooFewColumns {
        /// Slabs asked for.
        n_slabs: usize,
        /// Smallest slab width in columns.
        min_columns: usize,
        /// Columns needed.
        needed: usize,
        /// Columns of the grid.
        n_columns: usize,
    },
    /// No slabs asked for.
    #[error("a domain is split into at least one slab")]
    NoSlabs,
}

/// Slabs along x as ranges of the neighbour grid's columns: slab `s` holds the columns
/// `first_column[s]..first_column[s + 1]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Slabs {
    first_column: Vec<usize>,
}

impl Slabs {
    /// Borders that give each of `n_slabs` slabs about the same number of particles, from
    /// `counts[c]`, the particles in column c (over the whole domain), each slab at least
    /// `min_columns` wide (2 is the least for a halo of one column on each side that does not
    /// reach past the next slab). Border k is the column border where the running count first
    /// reaches k/n of the total, moved as little as the widths need.
    pub fn balanced(counts: &[u64], n_slabs: usize, min_columns: usize) -> Result<Self, DecompositionError> {
        let n_columns = counts.len();
        if n_slabs == 0 {
            return Err(DecompositionError::NoSlabs);
        }
        let min_columns = min_columns.max(1);
        let needed = n_slabs * min_columns;
        if needed > n_columns {
            return Err(DecompositionError::TooFewColumns { n_slabs, min_columns, needed, n_columns });
        }
        let total: u128 = counts.iter().map(|&c| c as u128).sum();
        let mut first_column = Vec::with_capacity(n_slabs + 1);
        first_column.push(0);
        let (mut column, mut running) = (0usize, 0u128);
        for k in 1..n_slabs {
            // Integer target k·total/n: the same border on every process.
            let target = total * k as u128 / n_slabs as u128;
            while column < n_columns && running + (counts[column] as u128) <= target {
                running += counts[column] as u128;
                column += 1;
            }
            // Take the border nearer the target (before or after the column that crosses it).
            if column < n_columns {
                let after = running + counts[column] as u128;
                if after - target < target - running {
                    running = after;
                    column += 1;
                }
            }
            let previous = *first_column.last().unwrap_or(&0);
            let lowest = previous + min_columns;
            let highest = n_columns - (n_slabs - k) * min_columns;
            let border = column.clamp(lowest, highest);
            // Keep the running count in step with a border the widths moved.
            while column < border {
                running += counts[column] as u128;
                column += 1;
            }
            while column > border {
                column -= 1;
                running -= counts[column] as u128;
            }
            first_column.push(border);
        }
        first_column.push(n_columns);
        Ok(Self { first_column })
    }

    /// Number of slabs.
    pub fn n_slabs(&self) -> usize {
        self.first_column.len() - 1
    }

    /// Number of columns of the grid.
    pub fn n_columns(&self) -> usize {
        *self.first_column.last().unwrap_or(&0)
    }

    /// The columns of slab `s`.
    pub fn columns(&self, s: usize) -> Range<usize> {
        self.first_column[s]..self.first_column[s + 1]
    }

    /// The slab that holds column `c` (the last for a column past the grid, as the grid clamps
    /// a particle outside it into its border column).
    pub fn slab_of_column(&self, c: usize) -> usize {
        // The first slab whose end is past c.
        let after = self.first_column[1..].partition_point(|&end| end <= c);
        after.min(self.n_slabs() - 1)
    }

    /// The columns slab `s` copies from its neighbours, `reach` columns on each side of it
    /// (1 for the grid of one search radius), as at most two ranges: left of its first column,
    /// right of its last; with `periodic` the ranges wrap round the domain's ends (and may
    /// then be empty where the slab is the whole domain).
    pub fn halo_columns(&self, s: usize, reach: usize, periodic: bool) -> [Range<usize>; 2] {
        let n = self.n_columns();
        let own = self.columns(s);
        if periodic {
            // Columns taken modulo n, at most half of the others' on each side, so that the
            // halos neither wrap onto the slab's own columns nor overlap each other.
            let reach = reach.min(n.saturating_sub(own.len()) / 2);
            // The left halo ends where the slab starts.
            let left_start = (own.start + n - reach) % n;
            let left = if reach == 0 { 0..0 } else { left_start..left_start + reach };
            let right = if reach == 0 { 0..0 } else { own.end % n..own.end % n + reach };
            [left, right]
        } else {
            [own.start.saturating_sub(reach)..own.start, own.end..(own.end + reach).min(n)]
        }
    }

    /// Largest slab's particle count over the mean slab's (1 for a perfect balance), from the
    /// particles per column.
    pub fn imbalance(&self, counts: &[u64]) -> f64 {
        let per_slab: Vec<u64> = (0..self.n_slabs()).map(|s| counts[self.columns(s)].iter().sum()).collect();
        let total: u64 = per_slab.iter().sum();
        if total == 0 {
            return 1.0;
        }
        let largest = per_slab.iter().copied().max().unwrap_or(0);
        largest as f64 * self.n_slabs() as f64 / total as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn borders_balance_the_counts_and_keep_the_widths() {
        // A dam-break-like histogram: a full column of water over the first fifth, a thin layer
        // after.
        let counts: Vec<u64> = (0..100).map(|c| if c < 20 { 50 } else { 5 }).collect();
        let total: u64 = counts.iter().sum();
        let slabs = Slabs::balanced(&counts, 4, 2).unwrap();
        assert_eq!(slabs.n_slabs(), 4);
        assert_eq!(slabs.n_columns(), 100);
        for s in 0..4 {
            let held: u64 = counts[slabs.columns(s)].iter().sum();
            // Within one column's worth (50) of a quarter.
            assert!((held as i64 - (total / 4) as i64).abs() <= 50, "slab {s}: {held} of {total}");
            assert!(slabs.columns(s).len() >= 2);
        }
        assert!(slabs.imbalance(&counts) < 1.15, "{}", slabs.imbalance(&counts));
        // Every column in exactly one slab, in order.
        for c in 0..100 {
            assert!(slabs.columns(slabs.slab_of_column(c)).contains(&c));
        }
        assert_eq!(slabs.slab_of_column(1000), 3);
        // One slab: the whole domain.
        assert_eq!(Slabs::balanced(&counts, 1, 2).unwrap().columns(0), 0..100);
    }

    #[test]
    fn widths_win_over_balance_and_too_many_slabs_are_refused() {
        // All particles in one column: the borders still give each slab two columns.
        let mut counts = vec![0u64; 10];
        counts[0] = 1000;
        let slabs = Slabs::balanced(&counts, 3, 2).unwrap();
        assert_eq!([slabs.columns(0), slabs.columns(1), slabs.columns(2)], [0..2, 2..4, 4..10]);
        let error = Slabs::balanced(&counts, 6, 2).unwrap_err();
        assert_eq!(error, DecompositionError::TooFewColumns { n_slabs: 6, min_columns: 2, needed: 12, n_columns: 10 });
        assert!(error.to_string().contains("fewer processes"));
        assert_eq!(Slabs::balanced(&counts, 0, 2).unwrap_err(), DecompositionError::NoSlabs);
    }

    #[test]
    fn halos_are_the_columns_beside_a_slab() {
        let counts = vec![1u64; 12];
        let slabs = Slabs::balanced(&counts, 3, 2).unwrap();
        assert_eq!([slabs.columns(0), slabs.columns(1), slabs.columns(2)], [0..4, 4..8, 8..12]);
        assert_eq!(slabs.halo_columns(0, 1, false), [0..0, 4..5]);
        assert_eq!(slabs.halo_columns(1, 1, false), [3..4, 8..9]);
        assert_eq!(slabs.halo_columns(2, 1, false), [7..8, 12..12]);
        // A wider reach is cut only by the domain's ends.
        assert_eq!(slabs.halo_columns(1, 3, false), [1..4, 8..11]);
        assert_eq!(slabs.halo_columns(0, 6, false), [0..0, 4..10]);
        // Periodic: the end slabs see each other across the domain's ends.
        assert_eq!(slabs.halo_columns(0, 1, true), [11..12, 4..5]);
        assert_eq!(slabs.halo_columns(2, 1, true), [7..8, 0..1]);
        // One slab over a periodic domain has no halo: its own columns are its neighbours'.
        let whole = Slabs::balanced(&counts, 1, 2).unwrap();
        assert_eq!(whole.halo_columns(0, 1, true), [0..0, 0..0]);
    }
}
