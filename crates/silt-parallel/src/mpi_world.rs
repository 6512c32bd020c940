//! [`Processes`] over MPI (cargo feature `mpi`): rsmpi's world communicator.

use crate::Processes;
use mpi::collective::SystemOperation;
use mpi::datatype::PartitionMut;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

/// The MPI world of this run. MPI is initialised by [`World::initialize`] and finalised when the
/// value is dropped.
pub struct World {
    // Dropped last: finalises MPI.
    _universe: mpi::environment::Universe,
    world: SimpleCommunicator,
}

impl World {
    /// Initialises MPI; `None` if it was initialised already in this process.
    pub fn initialize() -> Option<Self> {
        let universe = mpi::initialize()?;
        let world = universe.world();
        Some(Self { _universe: universe, world })
    }
}

impl Processes for World {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn gather_all(&self, local: &[f64], all: &mut Vec<f64>) {
        let size = self.size();
        let mut counts = vec![0 as mpi::Count; size];
        self.world.all_gather_into(&(local.len() as mpi::Count), &mut counts[..]);
        let displacements: Vec<mpi::Count> = counts
            .iter()
            .scan(0, |start, &count| {
                let here = *start;
                *start += count;
                Some(here)
            })
            .collect();
        all.clear();
        all.resize(counts.iter().map(|&c| c as usize).sum(), 0.0);
        let mut partition = PartitionMut::new(&mut all[..], counts, &displacements[..]);
        self.world.all_gather_varcount_into(local, &mut partition);
    }

    fn max(&self, local: f64) -> f64 {
        let mut largest = local;
        self.world.all_reduce_into(&local, &mut largest, SystemOperation::max());
        largest
    }
}
