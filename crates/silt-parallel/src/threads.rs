//! [`Processes`] as threads of one process: each thread plays one rank, and the collective calls
//! meet at a barrier (a blocking wait, no spinning). For the tests of a split run, which then
//! need neither MPI nor `mpirun`.

use crate::Processes;
use std::sync::{Arc, Barrier, Mutex};

/// What the ranks deposit for one collective call: `slots[from][to]`.
struct Board {
    slots: Vec<Vec<Vec<u8>>>,
    values: Vec<Vec<f64>>,
}

/// One rank of a set of threads that play the processes of a run; made by [`Threads::world`],
/// one per thread.
pub struct Threads {
    rank: usize,
    size: usize,
    board: Arc<Mutex<Board>>,
    barrier: Arc<Barrier>,
}

impl Threads {
    /// `size` ranks sharing one board: hand one to each of `size` threads. Every collective call
    /// must be made by all of them, in the same order, as with MPI.
    pub fn world(size: usize) -> Vec<Threads> {
        let size = size.max(1);
        let board =
            Arc::new(Mutex::new(Board { slots: vec![vec![Vec::new(); size]; size], values: vec![Vec::new(); size] }));
        let barrier = Arc::new(Barrier::new(size));
        (0..size).map(|rank| Threads { rank, size, board: board.clone(), barrier: barrier.clone() }).collect()
    }

    fn board(&self) -> std::sync::MutexGuard<'_, Board> {
        // A rank that panicked poisons the board; the others then fail too, which is what a test wants.
        self.board.lock().expect("another rank panicked")
    }
}

impl Processes for Threads {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.size
    }

    fn gather_all(&self, local: &[f64], all: &mut Vec<f64>) {
        self.board().values[self.rank] = local.to_vec();
        self.barrier.wait();
        all.clear();
        for part in &self.board().values {
            all.extend_from_slice(part);
        }
        // Nobody deposits the next call's values before everyone has read these.
        self.barrier.wait();
    }

    fn max(&self, local: f64) -> f64 {
        let mut all = Vec::with_capacity(self.size);
        self.gather_all(&[local], &mut all);
        all.into_iter().fold(local, f64::max)
    }

    fn exchange(&self, outgoing: &[Vec<u8>], incoming: &mut [Vec<u8>]) {
        self.board().slots[self.rank].clone_from_slice(outgoing);
        self.barrier.wait();
        {
            let board = self.board();
            for (from, into) in incoming.iter_mut().enumerate() {
                into.clone_from(&board.slots[from][self.rank]);
            }
        }
        self.barrier.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_rank_gets_what_was_sent_to_it_and_the_same_reductions() {
        let world = Threads::world(3);
        let results: Vec<(Vec<Vec<u8>>, Vec<f64>, f64)> = std::thread::scope(|scope| {
            let handles: Vec<_> = world
                .iter()
                .map(|me| {
                    scope.spawn(move || {
                        let r = me.rank() as u8;
                        let outgoing: Vec<Vec<u8>> = (0..3u8).map(|to| vec![r, to, r * 10 + to]).collect();
                        let mut incoming = vec![Vec::new(); 3];
                        me.exchange(&outgoing, &mut incoming);
                        let mut all = Vec::new();
                        me.gather_all(&vec![r as f64; r as usize + 1], &mut all);
                        let largest = me.max(-(r as f64));
                        (incoming, all, largest)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("rank")).collect()
        });
        for (rank, (incoming, all, largest)) in results.iter().enumerate() {
            for (from, bytes) in incoming.iter().enumerate() {
                assert_eq!(bytes, &vec![from as u8, rank as u8, from as u8 * 10 + rank as u8]);
            }
            assert_eq!(all, &vec![0.0, 1.0, 1.0, 2.0, 2.0, 2.0]);
            assert_eq!(*largest, 0.0);
        }
    }
}
