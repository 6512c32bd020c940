//! MPI as the transport of a run split over several processes (issue 17): [`World`], the
//! `silt_parallel::Processes` of rsmpi's world communicator, with the cargo feature `mpi` (off
//! by default; without it this crate is empty).

#![warn(missing_docs)]

#[cfg(feature = "mpi")]
mod world;

#[cfg(feature = "mpi")]
pub use world::World;
