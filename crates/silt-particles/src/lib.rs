//! Particle storage and neighbour search.
//!
//! Owns the structure-of-arrays [`Particles`] store (one column per field, stable [`ParticleId`]s,
//! [`Kind`] and [`PhaseId`] per particle) and the cell-linked-list [`NeighbourSearch`] that fills a
//! compressed [`NeighbourList`].
//! [`Slabs`] splits a domain along x on the grid's column borders, for a run over several
//! processes.
//! It knows nothing of kernels, pressure or materials; see `ARCHITECTURE.md`.
//!
//! The store never assumes it holds the whole domain: indices are local to one store and are
//! invalidated by [`Particles::permute`] and [`Particles::retain`]; only ids are stable.

#![warn(missing_docs)]

mod decomposition;
mod neighbours;
mod store;

pub use decomposition::{DecompositionError, Slabs};
pub use neighbours::{
    CellOrder, NeighbourList, NeighbourSearch, brute_force_neighbours, brute_force_neighbours_periodic_x,
    disordered_pairs_per_row, reserve_for_rows, reserve_with_slack,
};
pub use store::{
    BodyId, Kind, NewParticle, ParticleId, Particles, PhaseId, RecordError, SnapshotMismatch, StepSnapshot,
};

/// Entries per rayon work item of an elementwise loop over the particles (no neighbour loop:
/// a vector update of a solver, a field copied or scaled). A few thousand take microseconds,
/// less than waking another thread for them, and a small system's solver iterations are mostly
/// such updates (a Bingham film of 920 particles ran slower on two threads than on one).
pub const MIN_ENTRIES_PER_TASK: usize = 4096;

/// Cell columns per rayon work item of a sum taken column by column of a [`CellOrder`], for the
/// same reason.
pub const MIN_COLUMNS_PER_TASK: usize = 32;
