//! Health checks after each step: a run that goes unstable stops with a diagnosis.

use crate::outflow::Bounds;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use silt_math::{Real, Vec2};
use silt_particles::{CellOrder, Kind, MIN_COLUMNS_PER_TASK, ParticleId, Particles};

/// Limits beyond which a run is declared diverged.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthLimits {
    /// Largest n/n0 of a fluid particle (compression far beyond what the sound speed allows
    /// means particles are overlapping). Default 1.5.
    #[serde(default = "default_max_density_ratio")]
    pub max_density_ratio: Real,
    /// Kinetic energy may not exceed this factor times the energy released so far (initial
    /// kinetic energy plus the potential energy lost), plus a floor of one spacing of fall of all
    /// fluid. Default 2.
    #[serde(default = "default_energy_factor")]
    pub max_energy_factor: Real,
    /// Largest share of the fluid that may leave through the sides of the domain no wall
    /// closes (a splash over an open top): past it the run stops, since the flow it was set up
    /// for has gone. Default 0.01.
    #[serde(default = "default_max_lost_fraction")]
    pub max_lost_fraction: Real,
    /// How many times a step that fails with a symptom of too long a step (particles
    /// overlapping past `max_density_ratio`, fluid through a wall, a value not finite, a
    /// pressure solve that fails) is taken again from its start with half the time step, before
    /// the run stops with the diagnosis. Default 3 (down to an eighth); 0 stops at once.
    #[serde(default = "default_max_step_halvings")]
    pub max_step_halvings: u32,
}

fn default_max_density_ratio() -> Real {
    1.5
}
fn default_energy_factor() -> Real {
    2.0
}
fn default_max_lost_fraction() -> Real {
    0.01
}
fn default_max_step_halvings() -> u32 {
    3
}

impl Default for HealthLimits {
    fn default() -> Self {
        Self {
            max_density_ratio: default_max_density_ratio(),
            max_energy_factor: default_energy_factor(),
            max_lost_fraction: default_max_lost_fraction(),
            max_step_halvings: default_max_step_halvings(),
        }
    }
}

/// Why a run stopped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum DivergenceReason {
    /// A position, velocity or pressure became NaN or infinite.
    NotFinite,
    /// A fluid particle went more than half a spacing past a side of the domain box that a
    /// wall closes (through the wall).
    LeftDomain,
    /// More fluid than the health limit allows left through the open sides of the domain.
    FluidLost,
    /// A fluid particle's n/n0 exceeded the limit.
    Compressed,
    /// Kinetic energy grew beyond what gravity released.
    EnergyGrowth,
    /// The pressure solver failed.
    PressureSolve(String),
}

impl DivergenceReason {
    /// Whether a shorter step may avoid this: particles overlapping, fluid through a wall, a
    /// value not finite or a failed pressure solve come from one step moving particles too far
    /// for its linearisation (the impact of a fast front on a wall); energy growth and fluid
    /// lost through open sides build up over many steps.
    pub fn may_pass_with_a_shorter_step(&self) -> bool {
        matches!(
            self,
            DivergenceReason::Compressed
                | DivergenceReason::LeftDomain
                | DivergenceReason::NotFinite
                | DivergenceReason::PressureSolve(_)
        )
    }
}

/// A diagnosis: which step, when, what, and the worst particle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("diverged at step {step}, t = {time:.6} s: {detail}")]
pub struct Divergence {
    /// Step that failed (the state is that after step `step − 1`).
    pub step: u64,
    /// Simulated time at the start of the failing step [s].
    pub time: Real,
    /// What went wrong.
    pub reason: DivergenceReason,
    /// Stable id of the worst particle, when one is to blame.
    pub particle: Option<ParticleId>,
    /// Its position [m] after the failing step.
    pub position: Option<(Real, Real)>,
    /// A sentence with the figures.
    pub detail: String,
}

/// Per-step figures of the fluid, reduced column by column of the neighbour grid so that they are
/// the same at any thread count, store order and number of processes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepStats {
    /// Fluid particles.
    pub n_fluid: usize,
    /// Kinetic energy per unit depth [J/m].
    pub kinetic_energy: Real,
    /// Potential energy per unit depth relative to the origin, −Σ m g·x [J/m].
    pub potential_energy: Real,
    /// Momentum of the fluid per unit depth, Σ m u [kg/s].
    pub momentum: Vec2,
    /// Largest fluid speed [m/s].
    pub max_speed: Real,
    /// Mean n/n0 over fluid particles.
    pub mean_density_ratio: Real,
    /// Largest n/n0 over fluid particles.
    pub max_density_ratio: Real,
    /// Index of the particle with the largest n/n0.
    max_density_index: usize,
    /// First particle with a non-finite value.
    non_finite_index: Option<usize>,
    /// First fluid particle past a closed side of the domain.
    escaped_index: Option<usize>,
    /// Whether this process holds the particle with the largest n/n0 (always, on one process).
    #[serde(skip)]
    holds_worst_density: bool,
    /// Fluid particles past an open side of the domain (removed at the start of the next step).
    pub n_leaving: usize,
}

/// What the figures are taken with.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Figures {
    /// Volume per particle per unit depth [m²].
    pub particle_volume: Real,
    /// Reference number density.
    pub n0: Real,
    /// Gravity for the potential energy [m/s²].
    pub gravity: Vec2,
    /// The domain's sides, for particles leaving or escaping.
    pub bounds: Bounds,
}

impl StepStats {
    fn merge(mut self, o: StepStats) -> StepStats {
        self.n_fluid += o.n_fluid;
        self.kinetic_energy += o.kinetic_energy;
        self.potential_energy += o.potential_energy;
        self.momentum += o.momentum;
        self.max_speed = self.max_speed.max(o.max_speed);
        self.mean_density_ratio += o.mean_density_ratio; // a sum until `finish`
        if o.max_density_ratio > self.max_density_ratio {
            self.max_density_ratio = o.max_density_ratio;
            self.max_density_index = o.max_density_index;
        }
        self.non_finite_index = self.non_finite_index.or(o.non_finite_index);
        self.escaped_index = self.escaped_index.or(o.escaped_index);
        self.n_leaving += o.n_leaving;
        self
    }

    /// The figures of the particles of `columns` (of the last build's column order `order`),
    /// one partial per column, each column's particles in the order's canonical sequence;
    /// `partials` is reused scratch, one entry per column of `columns` on return. `bounds` say
    /// when a fluid particle went through a wall and when it is leaving through an open side.
    /// Sum the partials with [`total`](Self::total): the same bits whatever the store's order,
    /// the thread count or the processes the columns are split over.
    pub(crate) fn gather_columns(
        particles: &Particles,
        figures: Figures,
        order: CellOrder<'_>,
        columns: std::ops::Range<usize>,
        partials: &mut Vec<StepStats>,
    ) {
        let Figures { particle_volume, n0, gravity, bounds } = figures;
        partials.resize(columns.len(), StepStats::default());
        partials.par_iter_mut().zip(columns).with_min_len(MIN_COLUMNS_PER_TASK).for_each(|(out, c)| {
            let mut s = StepStats::default();
            for &i in order.column(c) {
                let i = i as usize;
                let (x, u, p) = (particles.position[i], particles.velocity[i], particles.pressure[i]);
                if s.non_finite_index.is_none()
                    && !(x.x.is_finite() && x.y.is_finite() && u.x.is_finite() && u.y.is_finite() && p.is_finite())
                {
                    s.non_finite_index = Some(i);
                }
                if particles.kind[i] != Kind::Fluid {
                    continue;
                }
                let m = particles.density[i] * particle_volume;
                let speed2 = u.norm_squared();
                s.n_fluid += 1;
                s.kinetic_energy += 0.5 * m * speed2;
                s.potential_energy -= m * gravity.dot(&x);
                s.momentum += u * m;
                s.max_speed = s.max_speed.max(speed2.sqrt());
                let ratio = particles.number_density[i] / n0;
                s.mean_density_ratio += ratio;
                if ratio > s.max_density_ratio {
                    s.max_density_ratio = ratio;
                    s.max_density_index = i;
                }
                // Past an open side the particle has left the problem (removed at the start of
                // the next step); past a closed one it went through a wall.
                if bounds.leaving(x) {
                    s.n_leaving += 1;
                }
                if s.escaped_index.is_none() && bounds.leaked(x) {
                    s.escaped_index = Some(i);
                }
            }
            *out = s;
        });
    }

    /// The partials of [`gather_columns`](Self::gather_columns) added column after column, the
    /// mean density ratio divided out.
    pub(crate) fn total(partials: &[StepStats]) -> StepStats {
        let mut total = partials.iter().fold(StepStats::default(), |a, &b| a.merge(b));
        total.holds_worst_density = true;
        total.finish()
    }

    fn finish(mut self) -> StepStats {
        if self.n_fluid > 0 {
            self.mean_density_ratio /= self.n_fluid as Real;
        }
        self
    }

    /// Quantities a split run sums over the processes, per column partial.
    pub(crate) const SUMMED: usize = 7;

    /// This partial's summed quantities (see [`SUMMED`](Self::SUMMED)), appended to `out`.
    pub(crate) fn push_sums(&self, out: &mut Vec<Real>) {
        out.extend_from_slice(&[
            self.n_fluid as Real,
            self.kinetic_energy,
            self.potential_energy,
            self.momentum.x,
            self.momentum.y,
            self.mean_density_ratio,
            self.n_leaving as Real,
        ]);
    }

    /// The whole domain's figures: the sums of every process (`sums`, see
    /// [`push_sums`](Self::push_sums)) and the largest speed and n/n0 (`largest`), with this
    /// process's own particles to blame (its indices: kept only where they are the worst).
    pub(crate) fn with_totals(mut self, sums: &[Real], largest_speed: Real, largest_density_ratio: Real) -> StepStats {
        self.n_fluid = sums[0] as usize;
        self.kinetic_energy = sums[1];
        self.potential_energy = sums[2];
        self.momentum = Vec2::new(sums[3], sums[4]);
        self.mean_density_ratio = sums[5];
        self.n_leaving = sums[6] as usize;
        self.max_speed = largest_speed;
        self.holds_worst_density = self.max_density_ratio >= largest_density_ratio;
        self.max_density_ratio = largest_density_ratio;
        self.finish()
    }

    /// Checks the figures against the limits. `released_energy` is the initial kinetic energy
    /// plus the potential energy lost so far; `energy_floor` the allowance of a small fall.
    pub(crate) fn check(
        &self,
        particles: &Particles,
        limits: &HealthLimits,
        released_energy: Real,
        energy_floor: Real,
        step: u64,
        time: Real,
    ) -> Result<(), Divergence> {
        let at = |i: usize| (Some(particles.id[i]), Some((particles.position[i].x, particles.position[i].y)));
        let fail = |reason, i: Option<usize>, detail: String| {
            let (particle, position) = i.map(at).unwrap_or((None, None));
            Err(Divergence { step, time, reason, particle, position, detail })
        };
        if let Some(i) = self.non_finite_index {
            return fail(
                DivergenceReason::NotFinite,
                Some(i),
                format!("particle {} has a non-finite position, velocity or pressure", particles.id[i].0),
            );
        }
        if let Some(i) = self.escaped_index {
            let x = particles.position[i];
            return fail(
                DivergenceReason::LeftDomain,
                Some(i),
                format!("fluid particle {} left the domain at ({:.4}, {:.4}) m", particles.id[i].0, x.x, x.y),
            );
        }
        // On a split run the worst particle's process reports it, the others nothing.
        if self.max_density_ratio > limits.max_density_ratio && self.holds_worst_density {
            let i = self.max_density_index;
            return fail(
                DivergenceReason::Compressed,
                Some(i),
                format!(
                    "fluid particle {} reached n/n0 = {:.3} (limit {}); particles overlap: reduce the time step (CFL number) or raise the sound speed",
                    particles.id[i].0, self.max_density_ratio, limits.max_density_ratio
                ),
            );
        }
        let bound = limits.max_energy_factor * released_energy.max(0.0) + energy_floor;
        if self.kinetic_energy > bound {
            return fail(
                DivergenceReason::EnergyGrowth,
                None,
                format!(
                    "kinetic energy {:.4e} J/m exceeds {:.4e} J/m ({} × the energy released by gravity); the scheme is unstable at this time step",
                    self.kinetic_energy, bound, limits.max_energy_factor
                ),
            );
        }
        Ok(())
    }
}
