//! Reductions across the processes of a run split into slabs along x (issue 17), so that a sum
//! over particles gives the same bits on any number of processes.
//!
//! A sum over particles is taken column by column of the neighbour grid, each column's terms in
//! its canonical order (`silt_particles::CellOrder`), and then over the columns in column order.
//! Slabs are whole columns (`silt_particles::Slabs`), so each process sums its own columns'
//! partials exactly as one process would; [`column_sum`] gathers every process's partials in
//! rank order, which is column order, and adds them left to right: the same operations in the
//! same order as on one process.
//!
//! [`Processes`] is what the reductions need of the transport: [`OneProcess`] for a run on one
//! process, [`Threads`] for several processes as threads of one (the tests of a split run), and
//! `silt_mpi::World` over MPI (crate `silt-mpi`, with its cargo feature `mpi`).

#![warn(missing_docs)]

mod threads;

pub use threads::Threads;

/// The processes of a run, as the reductions see them.
pub trait Processes {
    /// This process's rank, 0 ≤ rank < size.
    fn rank(&self) -> usize;

    /// The number of processes.
    fn size(&self) -> usize;

    /// Every process's `local` values, concatenated in rank order, into `all` (resized to the
    /// total length); the processes may hold different numbers of values.
    fn gather_all(&self, local: &[f64], all: &mut Vec<f64>);

    /// The largest of every process's `local` (order-free, so the same bits anywhere).
    fn max(&self, local: f64) -> f64;

    /// Every process sends `outgoing[r]` to each rank `r` (empty for none) and receives into
    /// `incoming[r]` what rank `r` sent to it: an all-to-all of bytes, the particle records of
    /// a halo refresh or a migration. Both slices are `size()` long.
    fn exchange(&self, outgoing: &[Vec<u8>], incoming: &mut [Vec<u8>]);

    /// As [`exchange`](Self::exchange), where every process already knows what it receives:
    /// `incoming[r]` comes sized to the bytes rank `r` sends it (empty for none), and rank `r`'s
    /// `outgoing` to this one is exactly that long. Messages then go between the pairs that
    /// have something to say only (a halo's neighbours), not between every pair. The default is
    /// the all-to-all.
    fn exchange_known(&self, outgoing: &[Vec<u8>], incoming: &mut [Vec<u8>]) {
        self.exchange(outgoing, incoming);
    }
}

/// A run on one process: the reductions are the local values.
#[derive(Clone, Copy, Debug, Default)]
pub struct OneProcess;

impl Processes for OneProcess {
    fn rank(&self) -> usize {
        0
    }

    fn size(&self) -> usize {
        1
    }

    fn gather_all(&self, local: &[f64], all: &mut Vec<f64>) {
        all.clear();
        all.extend_from_slice(local);
    }

    fn max(&self, local: f64) -> f64 {
        local
    }

    fn exchange(&self, outgoing: &[Vec<u8>], incoming: &mut [Vec<u8>]) {
        incoming[0].clone_from(&outgoing[0]);
    }
}

/// The sum over the whole domain from this process's column partials (its slab's columns, in
/// order), `gathered` a reused buffer: every process's partials in rank order, added left to
/// right, which is exactly the one-process sum of the same partials.
pub fn column_sum(processes: &impl Processes, own_partials: &[f64], gathered: &mut Vec<f64>) -> f64 {
    processes.gather_all(own_partials, gathered);
    gathered.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Several "processes" in one: each gathers the others' partials from a shared table.
    struct Shared<'a> {
        rank: usize,
        parts: &'a [Vec<f64>],
    }

    impl Processes for Shared<'_> {
        fn rank(&self) -> usize {
            self.rank
        }
        fn size(&self) -> usize {
            self.parts.len()
        }
        fn gather_all(&self, _local: &[f64], all: &mut Vec<f64>) {
            all.clear();
            for part in self.parts {
                all.extend_from_slice(part);
            }
        }
        fn max(&self, local: f64) -> f64 {
            self.parts.iter().flatten().copied().fold(local, f64::max)
        }
        fn exchange(&self, _outgoing: &[Vec<u8>], _incoming: &mut [Vec<u8>]) {
            unreachable!("not used by the sums")
        }
    }

    #[test]
    fn the_sum_is_the_same_bits_on_any_split() {
        // Partials of very different sizes, whose sum depends on the order of the additions.
        // Large values of alternating sign among small ones.
        let partials: Vec<f64> = (0..97)
            .map(|c| {
                let large = if c % 4 == 0 { 1e16 * if (c / 4) % 2 == 0 { 1.0 } else { -1.0 } } else { 0.0 };
                large + (c % 7) as f64 * 0.37 + 0.1
            })
            .collect();
        let mut gathered = Vec::new();
        let one = column_sum(&OneProcess, &partials, &mut gathered);
        assert_eq!(one.to_bits(), partials.iter().sum::<f64>().to_bits());
        let pairwise: f64 = partials.chunks(8).map(|c| c.iter().sum::<f64>()).sum();
        assert_ne!(one.to_bits(), pairwise.to_bits(), "the data must be order-sensitive");
        for borders in [vec![0, 40, 97], vec![0, 1, 2, 50, 97], vec![0, 30, 31, 60, 97]] {
            let parts: Vec<Vec<f64>> = borders.windows(2).map(|w| partials[w[0]..w[1]].to_vec()).collect();
            for rank in 0..parts.len() {
                let shared = Shared { rank, parts: &parts };
                let sum = column_sum(&shared, &parts[rank], &mut gathered);
                assert_eq!(sum.to_bits(), one.to_bits(), "borders {borders:?}, rank {rank}");
            }
        }
    }
}
