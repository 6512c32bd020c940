//! The coupling layer: one MPS time step, composed from the other crates.
//!
//! Owns [`Simulation`] (the particle state plus the scratch the step reuses), its [`Params`], the
//! fractional step of METHOD.md §4 as named stages, time-step control, health checks that stop a
//! run with a [`Divergence`] diagnosis, open boundaries, and [`Probe`]s. It is the only crate
//! that sequences stages and the only one that mutates [`Particles`] across stages; it reads no
//! files. See `ARCHITECTURE.md`.

#![warn(missing_docs)]

mod config;
mod friction;
mod health;
mod krylov;
mod open;
mod outflow;
mod pore;
mod probes;
mod split;
mod step;
mod viscous;

pub use config::{
    ArtificialViscositySettings, BodyState, Params, Phase, PressureSplitting, SetupError, ShiftingSettings,
    TimeStepLimits,
};
pub use friction::FrictionPressure;
pub use health::{Divergence, DivergenceReason, HealthLimits, StepStats};
pub use open::{InflowVelocity, OpenBoundary};
pub use outflow::OpenSides;
pub use pore::PoreSettings;
pub use probes::{Probe, connected_front};
pub use silt_particles::Particles;
pub use silt_pressure::PressureGradient;
pub use split::{HALO_MARGIN, Split, SplitTiming};
pub use step::{RestoreError, Simulation, SimulationState, StepReport};
pub use viscous::ViscousSolver;
