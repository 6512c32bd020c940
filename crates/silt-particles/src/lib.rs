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
