//! [`Processes`] over MPI (cargo feature `mpi`): rsmpi's world communicator.

use crate::Processes;
use mpi::collective::SystemOperation;
use mpi::datatype::PartitionMut;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::cell::RefCell;

/// The MPI world of this run. MPI is initialised by [`World::initialize`] and finalised when the
/// value is dropped.
pub struct World {
    world: SimpleCommunicator,
    /// Per-rank counts and displacements of a gather, reused (no allocation per reduction).
    layout: RefCell<(Vec<mpi::Count>, Vec<mpi::Count>)>,
    // Declared last, dropped last: finalises MPI after the communicator.
    _universe: mpi::environment::Universe,
}

impl World {
    /// Initialises MPI; `None` if it was initialised already in this process.
    pub fn initialize() -> Option<Self> {
        let universe = mpi::initialize()?;
        let world = universe.world();
        Some(Self { world, layout: RefCell::new((Vec::new(), Vec::new())), _universe: universe })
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
        let mut layout = self.layout.borrow_mut();
        let (counts, displacements) = &mut *layout;
        counts.resize(self.size(), 0);
        self.world.all_gather_into(&(local.len() as mpi::Count), &mut counts[..]);
        displacements.clear();
        let mut start = 0;
        for &count in counts.iter() {
            displacements.push(start);
            start += count;
        }
        all.clear();
        all.resize(start as usize, 0.0);
        let mut partition = PartitionMut::new(&mut all[..], &counts[..], &displacements[..]);
        self.world.all_gather_varcount_into(local, &mut partition);
    }

    fn max(&self, local: f64) -> f64 {
        let mut largest = local;
        self.world.all_reduce_into(&local, &mut largest, SystemOperation::max());
        largest
    }
}
