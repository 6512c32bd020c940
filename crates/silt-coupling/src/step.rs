//! The fractional step of METHOD.md §4 and the state it advances: [`Simulation`], its setup,
//! restart state and time-step control. `advance` lists the stages; their bodies, and the
//! optional physics a scene switches on, are in `stages`.

mod stages;

use crate::config::{BodyState, Params, Phase, PressureSplitting, SetupError};
use crate::health::{Divergence, StepStats};
use crate::open::{OpenBoundaries, OpenBoundary};
use crate::outflow::{Bounds, OpenSides};
use crate::split::{self, Split};
use crate::viscous::ViscousSolver;
use serde::Serialize;
use silt_math::{Real, Vec2};
use silt_operators::{KernelWeight, Reference};
use silt_parallel::Processes;
use silt_particles::{Kind, NeighbourList, NeighbourSearch, Particles, StepSnapshot};
use silt_pressure::{CflSignal, Method, Policy, PressureReport, PressureSolver};
use silt_rheology::Rheology;
use stages::Modules;

/// Rows per rayon work item in the per-particle updates.
const MIN_ROWS: usize = 512;

/// Figures of one step, for diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepReport {
    /// Time step used [s].
    pub dt: Real,
    /// Simulated time after the step [s].
    pub time: Real,
    /// Fluid statistics after the step.
    pub stats: StepStats,
    /// The pressure solver's report.
    pub pressure: PressureReport,
    /// Whether the neighbour list had to be rebuilt at x* (displacement beyond the skin).
    pub rebuilt_at_prediction: bool,
    /// How many times the step was halved before it passed (`HealthLimits::max_step_halvings`):
    /// `dt` is then the time step of the first limits over 2^halvings.
    pub halvings: u32,
    /// Conjugate-gradient iterations of the implicit viscous solve (0 when explicit).
    pub viscous_iterations: usize,
    /// Largest particle shift of the step [m] (0 without shifting).
    pub max_shift: Real,
    /// Mean particle shift over the fluid [m] (0 without shifting).
    pub mean_shift: Real,
}

/// Scratch reused by every step (no allocation once the particle count is steady).
#[derive(Debug, Default)]
struct Scratch {
    force: Vec<Vec2>,
    gradient: Vec<Vec2>,
    source: Vec<bool>,
    fluid: Vec<bool>,
    partials: Vec<StepStats>,
    /// Positions at the last neighbour-list build.
    built_at: Vec<Vec2>,
    /// Velocities for the viscous stress: fluid as is, boundary particles mirrored for no-slip.
    shear_velocity: Vec<Vec2>,
    /// Particles whose own velocity enters the no-slip mirror: fluid and open-boundary buffers.
    flowing: Vec<bool>,
    /// On a split run, the particles of this process's slab by the column of their position
    /// at the step's start (see `split`).
    owned: Vec<bool>,
    /// On a split run, the column partials of the step's figures, and their sums.
    column_partials: Vec<Real>,
    column_totals: Vec<Real>,
}

/// Heap bytes a vector holds (its capacity).
fn capacity_bytes<T>(v: &Vec<T>) -> usize {
    v.capacity() * std::mem::size_of::<T>()
}

impl Scratch {
    /// Heap bytes held by every buffer of the step's scratch.
    fn heap_bytes(&self) -> usize {
        capacity_bytes(&self.force)
            + capacity_bytes(&self.gradient)
            + capacity_bytes(&self.source)
            + capacity_bytes(&self.fluid)
            + capacity_bytes(&self.partials)
            + capacity_bytes(&self.built_at)
            + capacity_bytes(&self.shear_velocity)
            + capacity_bytes(&self.flowing)
            + capacity_bytes(&self.owned)
            + capacity_bytes(&self.column_partials)
            + capacity_bytes(&self.column_totals)
    }
}

/// Everything that, together with the scene, determines the rest of a run: restoring it into a
/// simulation built from the same scene continues bit for bit as if never stopped.
///
/// The neighbour list is not stored; it is rebuilt from `built_at`, the positions it was last
/// built at, which gives the same pairs in the same order.
#[derive(Clone, Debug)]
pub struct SimulationState {
    /// Particles, in their current (cell-sorted) order, with the id counter.
    pub particles: Particles,
    /// Simulated time [s].
    pub time: Real,
    /// Steps taken.
    pub step: u64,
    /// Time step of the last step [s].
    pub last_dt: Real,
    /// Whether each body (wall, gate) is still present.
    pub bodies_present: Vec<bool>,
    /// Positions at the last neighbour-list build [m].
    pub built_at: Vec<Vec2>,
    /// Mechanical energy at t = 0 [J/m], the reference of the energy check.
    pub initial_mechanical_energy: Real,
    /// Energy scale below which the energy check is not applied [J/m].
    pub energy_floor: Real,
    /// Largest μ/ρ at the last viscosity update [m²/s] (the next step's viscous limit).
    pub max_kinematic_viscosity: Real,
    /// Work of gravity along a periodic x so far [J/m].
    pub periodic_work: Real,
    /// Energy brought in through inlets so far (kinetic, potential and flow work), less the
    /// potential energy of the particles that left through outlets and sinks [J/m].
    pub open_work: Real,
    /// Particles that crossed each open boundary so far (entered at an inlet, left at an outlet
    /// or a sink), in the order of the open boundaries.
    pub open_crossings: Vec<u64>,
    /// Fluid particles that left through the open sides of the domain so far.
    pub fluid_lost: u64,
}

/// A state that does not fit the simulation it is restored into.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("the saved state does not fit this scene: {0}")]
pub struct RestoreError(pub String);

/// A running MPS simulation: the particle state, its parameters and the reusable scratch.
pub struct Simulation {
    /// The particles (persistent state).
    pub particles: Particles,
    /// Simulated time [s].
    pub time: Real,
    /// Steps taken.
    pub step: u64,
    params: Params,
    phases: Vec<Phase>,
    bodies: Vec<BodyState>,
    pressure: Box<dyn PressureSolver>,
    weight: KernelWeight,
    search: NeighbourSearch,
    list: NeighbourList,
    scratch: Scratch,
    /// The optional physics the scene switched on.
    modules: Modules,
    /// Inlets, outlets and sinks.
    open: OpenBoundaries,
    last_good: StepSnapshot,
    initial_mechanical_energy: Real,
    energy_floor: Real,
    last_report: StepReport,
    /// Largest μ/ρ of a fluid particle at the last viscosity update [m²/s] (0 before any).
    max_kinematic_viscosity: Real,
    /// Work done on the fluid by the x component of gravity when x is periodic [J/m]: wrapped
    /// positions cannot carry that potential energy.
    periodic_work: Real,
    /// The slab of a domain split over several processes, when the run is split.
    split: Option<Split>,
    /// On a split run, the fluid lost through open sides by all processes so far, and the
    /// energy it took away [J/m] (each process counts only its own particles).
    split_lost: (u64, Real),
}

/// Why a scene cannot run in a build without the physics modules, if it cannot.
fn compiled_out_module(params: &Params, phases: &[Phase]) -> Option<&'static str> {
    if cfg!(feature = "modules") {
        return None;
    }
    let densities: Vec<Real> = phases.iter().map(|ph| ph.rest_density).collect();
    if phases.iter().any(|ph| ph.material.needs_strain_rate()) {
        Some("a non-Newtonian rheology")
    } else if params.turbulence.is_some() {
        Some("turbulence")
    } else if params.viscous_solver != ViscousSolver::Explicit {
        Some("the implicit viscous solve")
    } else if densities.iter().any(|&rho| rho != densities[0]) {
        Some("a second phase of another density")
    } else {
        None
    }
}

impl Simulation {
    /// A simulation at t = 0, with the lattice constants of `params.reference` and the initial
    /// number density.
    pub fn new(
        particles: Particles,
        phases: Vec<Phase>,
        bodies: Vec<BodyState>,
        params: Params,
        pressure: Box<dyn PressureSolver>,
    ) -> Result<Self, SetupError> {
        if particles.count(Kind::Fluid) == 0 {
            return Err(SetupError::NoFluid);
        }
        if let Some(ph) = particles.phase.iter().find(|ph| ph.0 as usize >= phases.len()) {
            return Err(SetupError::UnknownPhase(ph.0, phases.len()));
        }
        if let Some(b) =
            particles.body.iter().zip(&particles.kind).find(|(b, k)| k.is_boundary() && b.0 as usize >= bodies.len())
        {
            return Err(SetupError::UnknownBody(b.0.0, bodies.len()));
        }
        if let Some(what) = compiled_out_module(&params, &phases) {
            return Err(SetupError::ModuleCompiledOut(what.to_string()));
        }
        if let (PressureSplitting::Incremental, Some(why)) = (params.splitting, pressure.incremental_unsupported()) {
            return Err(SetupError::Splitting(why.to_string()));
        }
        let modules = Modules::new(&params, &phases, &pressure.policy())?;
        let mut particles = particles;
        modules.size_optional_columns(&mut particles);
        // The scene pushed its particles one by one: the columns' spare capacity is up to their
        // length again (about 20 bytes per particle on the dam break).
        particles.shrink_to_fit();
        let Reference { particle_spacing: l0, influence_radius: r_e, .. } = params.reference;
        let weight = params.kernel.with_radius(r_e);
        let lattice = Reference::from_lattice(&weight, l0);
        if lattice != params.reference {
            return Err(SetupError::ReferenceMismatch(params.reference.n0, lattice.n0));
        }
        let search_radius = r_e + params.neighbour_skin;
        // The grid covers the domain plus the wall layers; anything outside is binned at the border.
        let pad = r_e + 2.0 * l0 + search_radius;
        let (lo, hi) = params.domain;
        let search = if params.periodic_x {
            NeighbourSearch::periodic_x(Vec2::new(lo.x, lo.y - pad), Vec2::new(hi.x, hi.y + pad), search_radius)
        } else {
            NeighbourSearch::new(lo - Vec2::repeat(pad), hi + Vec2::repeat(pad), search_radius)
        };
        let open = OpenBoundaries::none(bodies.len());
        let mut sim = Simulation {
            particles,
            time: 0.0,
            step: 0,
            params,
            phases,
            bodies,
            pressure,
            weight,
            search,
            list: NeighbourList::new(),
            scratch: Scratch::default(),
            modules,
            open,
            last_good: StepSnapshot::new(),
            initial_mechanical_energy: 0.0,
            energy_floor: 0.0,
            last_report: StepReport::default(),
            max_kinematic_viscosity: 0.0,
            periodic_work: 0.0,
            split: None,
            split_lost: (0, 0.0),
        };
        sim.find_open_sides();
        sim.settle_initial_state();
        let g = sim.params.gravity.norm();
        let mass: Real = (0..sim.particles.len())
            .filter(|&i| sim.particles.kind[i] == Kind::Fluid)
            .map(|i| sim.particles.density[i] * sim.particle_volume())
            .sum();
        sim.energy_floor = mass * g * l0;
        Ok(sim)
    }

    /// Sorts the particles, takes their number density and the initial energy and report: the
    /// state at t = 0 once the particle set is final.
    fn settle_initial_state(&mut self) {
        self.reorder();
        let l0 = self.params.reference.particle_spacing;
        self.list.reserve_pairs_per_row(silt_particles::disordered_pairs_per_row(self.list.search_radius(), l0));
        self.refresh_number_density();
        let stats = self.gather_stats_with(self.params.gravity);
        self.initial_mechanical_energy = stats.kinetic_energy + stats.potential_energy;
        self.last_report = StepReport { dt: 0.0, time: 0.0, stats, ..StepReport::default() };
    }

    /// Which sides of the domain no wall (or open-boundary buffer) closes: fluid leaving through
    /// them is removed and counted instead of stopping the run (see [`OpenSides`]).
    fn find_open_sides(&mut self) {
        let l0 = self.params.reference.particle_spacing;
        // The wall layer lies within half a spacing (a diagonal: l0/√2) of the surface it lines.
        let sides = OpenSides::find(&self.particles, self.params.domain, l0, 1.5 * l0, self.params.periodic_x);
        // A fluid particle may press up to half a spacing past the wall surface (onto the wall
        // layer) during an impact; past that it has gone through the wall.
        self.open.set_bounds(Bounds { domain: self.params.domain, margin: 0.5 * l0, sides });
    }

    /// Adds open boundaries (inlets, outlets, sinks) to a new simulation: each inlet and outlet
    /// gets a body for its buffer particles, and every inlet's buffer is filled on a lattice
    /// aligned with its section. Fluid particles already inside a buffer are removed.
    pub fn with_open_boundaries(mut self, open: Vec<OpenBoundary>) -> Result<Self, SetupError> {
        self.open =
            OpenBoundaries::new(open, &mut self.particles, &mut self.bodies, &self.phases, &self.params.reference)?;
        // A section with its buffer closes its side of the domain as a wall does.
        self.find_open_sides();
        self.settle_initial_state();
        Ok(self)
    }

    /// The state to save for a restart (see [`SimulationState`]).
    pub fn state(&self) -> SimulationState {
        SimulationState {
            particles: self.particles.clone(),
            time: self.time,
            step: self.step,
            last_dt: self.last_report.dt,
            bodies_present: self.bodies.iter().map(|b| b.present).collect(),
            built_at: self.scratch.built_at.clone(),
            initial_mechanical_energy: self.initial_mechanical_energy,
            energy_floor: self.energy_floor,
            max_kinematic_viscosity: self.max_kinematic_viscosity,
            periodic_work: self.periodic_work,
            open_work: self.open.work(),
            open_crossings: self.open.crossings().to_vec(),
            fluid_lost: self.open.lost(),
        }
    }

    /// Puts a saved state back into a simulation built from the same scene. The number of bodies
    /// and phases must match; the particle count may differ from the fresh build (gates removed,
    /// particles added or removed by open boundaries).
    pub fn restore(&mut self, state: SimulationState) -> Result<(), RestoreError> {
        let p = &state.particles;
        if !p.columns_consistent() || state.built_at.len() != p.len() {
            return Err(RestoreError("the particle columns have different lengths".into()));
        }
        if state.bodies_present.len() != self.bodies.len() {
            return Err(RestoreError(format!(
                "{} bodies saved, the scene has {}",
                state.bodies_present.len(),
                self.bodies.len()
            )));
        }
        if let Some(ph) = p.phase.iter().find(|ph| ph.0 as usize >= self.phases.len()) {
            return Err(RestoreError(format!(
                "a particle has phase {}, the scene has {} phases",
                ph.0,
                self.phases.len()
            )));
        }
        if p.body.iter().zip(&p.kind).any(|(b, k)| k.is_boundary() && b.0 as usize >= self.bodies.len()) {
            return Err(RestoreError("a boundary particle refers to a body the scene does not have".into()));
        }
        if state.open_crossings.len() != self.open.len() {
            return Err(RestoreError(format!(
                "{} open boundaries saved, the scene has {}",
                state.open_crossings.len(),
                self.open.len()
            )));
        }
        if !state.time.is_finite() || state.time < 0.0 {
            return Err(RestoreError(format!("time {} s", state.time)));
        }
        for (body, &present) in self.bodies.iter_mut().zip(&state.bodies_present) {
            body.present = present;
        }
        self.particles = state.particles;
        self.modules.size_optional_columns(&mut self.particles);
        self.time = state.time;
        self.step = state.step;
        self.initial_mechanical_energy = state.initial_mechanical_energy;
        self.energy_floor = state.energy_floor;
        self.max_kinematic_viscosity = state.max_kinematic_viscosity;
        self.periodic_work = state.periodic_work;
        self.open.restore(state.open_work, state.open_crossings, state.fluid_lost);
        // The same list as before the save: built from the same positions in the same order.
        self.search.build_by_id(&state.built_at, &self.particles.id, &mut self.list);
        self.scratch.built_at = state.built_at;
        let stats = self.gather_stats_with(self.params.gravity);
        self.last_report = StepReport { dt: state.last_dt, time: self.time, stats, ..StepReport::default() };
        Ok(())
    }

    /// Splits the run over the processes of `processes` (issue 17): slabs along x balanced by
    /// the particles per column, each process keeping its slab's particles and the halo copies
    /// beside it (see the `split` module). Every process calls this with a simulation built from
    /// the same scene (and restored from the same state, if any); each then steps its slab, and
    /// the whole domain's figures, frames and state come from the collective calls
    /// ([`gather_particles`](Self::gather_particles), [`gathered_state`](Self::gathered_state)).
    /// On one process this is the unsplit run. Refused for what a split run cannot do yet.
    pub fn split_over(mut self, processes: Box<dyn Processes + Send>) -> Result<Self, SetupError> {
        if let Some(what) = split::unsupported(
            self.pressure.unsplittable(),
            self.params.pore_pressure.is_some(),
            self.open.len() > 0,
            self.params.periodic_x,
        ) {
            return Err(SetupError::NotSplittable(what));
        }
        let stages = self.modules.neighbour_stages() + self.pressure.extra_halo_columns();
        let (split, keep) = Split::new(processes, &self.search, &self.scratch.built_at, stages)
            .map_err(|e| SetupError::NotSplittable(e.to_string()))?;
        // Each process's counts start from its own particles: only the first keeps the totals
        // a restored state brought.
        self.split_lost = (self.open.lost(), self.open.work());
        if split.rank() != 0 {
            self.open.restore(0.0, Vec::new(), 0);
        }
        let mut built_at = std::mem::take(&mut self.scratch.built_at);
        let mut k = 0;
        built_at.retain(|_| {
            k += 1;
            keep[k - 1]
        });
        self.particles.retain(|i| keep[i]);
        // The list as it was built, for the kept particles: the same rows as on one process.
        self.search.build_by_id(&built_at, &self.particles.id, &mut self.list);
        self.scratch.built_at = built_at;
        let mut split = split;
        split.index(&self.particles, self.search.cell_columns());
        self.split = Some(split);
        Ok(self)
    }

    /// The split of a run over several processes, if it is split.
    pub fn split(&self) -> Option<&Split> {
        self.split.as_ref()
    }

    /// The whole domain's particles in id order: on a split run a collective call that every
    /// process makes, the particles gathered on the first (`None` on the others); otherwise
    /// this simulation's particles.
    pub fn gather_particles(&mut self) -> Option<Particles> {
        match &mut self.split {
            Some(split) => split
                .gather_on_first(&self.particles, &self.scratch.built_at, &self.search)
                .expect("the processes exchange records of one layout")
                .map(|(particles, _)| particles),
            None => {
                let mut all = self.particles.clone();
                split::sort_by_id(&mut all);
                Some(all)
            }
        }
    }

    /// The state to save for a restart, of the whole domain: on a split run a collective call,
    /// the state gathered on the first process (`None` on the others), which resumes on any
    /// number of processes; otherwise [`state`](Self::state).
    pub fn gathered_state(&mut self) -> Option<SimulationState> {
        let Some(split) = &mut self.split else { return Some(self.state()) };
        let gathered = split
            .gather_on_first(&self.particles, &self.scratch.built_at, &self.search)
            .expect("the processes exchange records of one layout");
        let (particles, built_at) = gathered?;
        let mut state = self.state();
        state.particles = particles;
        state.built_at = built_at;
        (state.fluid_lost, state.open_work) = self.split_lost;
        Some(state)
    }

    /// On a split run, every process's particle count (its slab's, by position) and its halo
    /// copies, on the first process (`None` on the others; a collective call); on one process,
    /// the one count and no copies.
    pub fn particles_per_process(&mut self) -> Option<Vec<(usize, usize)>> {
        let Some(split) = &mut self.split else { return Some(vec![(self.particles.len(), 0)]) };
        let own = split.own_columns();
        let count = self.particles.position.iter().filter(|x| own.contains(&self.search.column_of(**x))).count();
        let copies = self.particles.len() - count;
        let mut bytes = (count as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(&(copies as u64).to_le_bytes());
        let mut all = Vec::new();
        split.gather_bytes(&bytes, &mut all);
        let read = |b: &[u8], k: usize| {
            b.get(8 * k..8 * k + 8).map_or(0, |b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
        };
        (split.rank() == 0).then(|| all.iter().map(|b| (read(b, 0), read(b, 1))).collect())
    }

    /// Flags true on any process of a split run (a collective call; on one process, the flags
    /// themselves): decisions that must be the same everywhere, such as stopping or saving.
    pub fn agree_any(&self, flags: [bool; 2]) -> (bool, bool) {
        match &self.split {
            Some(split) => (split.any(flags[0]), split.any(flags[1])),
            None => (flags[0], flags[1]),
        }
    }

    /// The particles of this process's slab, by the column of their position: all of them on
    /// an unsplit run.
    fn mark_owned(&mut self) {
        let mut owned = std::mem::take(&mut self.scratch.owned);
        owned.clear();
        match &self.split {
            Some(split) => {
                let search = &self.search;
                owned.extend(self.particles.position.iter().map(|x| split.owns_column(search.column_of(*x))));
            }
            None => owned.resize(self.particles.len(), true),
        }
        self.scratch.owned = owned;
    }

    /// Deals a split run's particles out again (see `split`): with `rebuild`, as the list is
    /// rebuilt at the current positions (the store then sorted by cell); otherwise keeping the
    /// list of the last build, rebuilt from the positions it was built at.
    fn repartition(&mut self, rebuild: bool) {
        let Some(mut split) = self.split.take() else { return };
        let built_at = (!rebuild).then_some(self.scratch.built_at.as_slice());
        let (particles, built_at) = split
            .repartition(&self.particles, built_at, &self.search)
            .expect("the processes exchange records of one layout");
        self.particles = particles;
        if rebuild {
            self.reorder();
        } else {
            self.search.build_by_id(&built_at, &self.particles.id, &mut self.list);
            self.scratch.built_at = built_at;
        }
        split.index(&self.particles, self.search.cell_columns());
        split.stale = false;
        self.split = Some(split);
        self.mark_owned();
    }

    /// On a split run, the pressure report's count of free-surface particles (fluid at zero
    /// pressure) over every process's own columns, not over its store, halo copies included.
    fn count_free_surface_over_processes(&mut self, report: &mut PressureReport) {
        let Some(split) = &mut self.split else { return };
        let order = self.search.cell_columns();
        let p = &self.particles;
        let own = split.own_columns();
        let here = own
            .flat_map(|c| order.column(c).iter())
            .filter(|&&i| p.kind[i as usize] == Kind::Fluid && p.pressure[i as usize] <= 0.0)
            .count();
        let mut total = [0.0];
        split.column_sums(&[here as Real], 1, &mut total);
        report.n_free_surface = total[0] as usize;
    }

    /// A step's failure agreed by every process of a split run: the first failing process's
    /// diagnosis (with its particle's position), or none; on one process, `result` itself.
    fn agree<T>(&mut self, result: Result<T, Divergence>) -> Result<T, Divergence> {
        let Some(split) = &mut self.split else { return result };
        let mut message = Vec::new();
        if let Err(d) = &result {
            let mut d = d.clone();
            if let (Some(id), None) = (d.particle, d.position)
                && let Some(i) = self.particles.id.iter().position(|&x| x == id)
            {
                d.position = Some((self.particles.position[i].x, self.particles.position[i].y));
            }
            message = serde_json::to_vec(&d).expect("a diagnosis serialises");
        }
        let first = split.first_message(&message);
        match (result, first.is_empty()) {
            (Ok(value), true) => Ok(value),
            (result, _) => Err(serde_json::from_slice(&first).unwrap_or_else(|_| match result {
                Err(d) => d,
                Ok(_) => unreachable!("a message only comes from a failure"),
            })),
        }
    }

    /// The sediment phase of the pore-pressure module, when it is on.
    pub fn pore_sediment_phase(&self) -> Option<u16> {
        self.params.pore_pressure.map(|p| p.sediment_phase)
    }

    /// Weight function in use.
    pub fn weight(&self) -> KernelWeight {
        self.weight
    }

    /// `n0`, `λ`, `l0`, `r_e` (the one copy, `params().reference`).
    pub fn reference(&self) -> Reference {
        self.params.reference
    }

    /// `x_j − x_i` between two positions, to the nearest periodic image when x is periodic.
    pub(crate) fn separation(&self, xi: Vec2, xj: Vec2) -> Vec2 {
        self.list.separation(xi, xj)
    }

    /// Parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Material phases.
    pub fn phases(&self) -> &[Phase] {
        &self.phases
    }

    /// The pressure method.
    pub fn pressure_method(&self) -> Method {
        self.pressure.policy().method
    }

    /// What the pressure method states about itself.
    pub fn pressure_policy(&self) -> Policy {
        self.pressure.policy()
    }

    /// Numerical sound speed c0 [m/s], when the pressure method has one (for reports).
    pub fn sound_speed(&self) -> Option<Real> {
        self.pressure.policy().sound_speed()
    }

    /// The report of the last step (or of the initial state).
    pub fn last_report(&self) -> &StepReport {
        &self.last_report
    }

    /// Volume per particle per unit depth, l0² [m²].
    pub fn particle_volume(&self) -> Real {
        self.params.reference.particle_spacing * self.params.reference.particle_spacing
    }

    /// The open boundaries, in the order they were given.
    pub fn open_boundaries(&self) -> impl Iterator<Item = &OpenBoundary> {
        self.open.boundaries()
    }

    /// Particles that crossed each open boundary so far: entered the flow at an inlet, left it at
    /// an outlet or a sink. Times `l0²` this is the volume per unit depth [m²].
    pub fn open_crossings(&self) -> &[u64] {
        self.open.crossings()
    }

    /// Fluid particles that left through the open sides of the domain so far (removed at the
    /// start of the step after they crossed).
    pub fn fluid_lost(&self) -> u64 {
        if self.split.is_some() { self.split_lost.0 } else { self.open.lost() }
    }

    /// The sides of the domain no wall closes.
    pub fn open_sides(&self) -> OpenSides {
        self.open.sides()
    }

    /// Approximate heap bytes held by the simulation (state, last good columns, neighbour structures,
    /// the step's scratch and the pressure solver's caches; not the optional modules' buffers).
    pub fn heap_bytes(&self) -> usize {
        self.pressure.heap_bytes()
            + self.particles.heap_bytes()
            + self.last_good.heap_bytes()
            + self.search.heap_bytes()
            + self.list.heap_bytes()
            + self.scratch.heap_bytes()
    }

    /// Gravity at time t, with the optional smooth ramp (½(1 − cos πt/T)).
    fn gravity_at(&self, t: Real) -> Vec2 {
        match self.params.gravity_ramp_time {
            Some(ramp) if ramp > 0.0 && t < ramp => {
                self.params.gravity * (0.5 * (1.0 - (std::f64::consts::PI * t / ramp).cos()))
            }
            _ => self.params.gravity,
        }
    }

    /// The time step the next step will use [s] (METHOD.md §4): the strictest of the CFL,
    /// viscous and body-force limits.
    pub fn next_dt(&self) -> Real {
        let l0 = self.params.reference.particle_spacing;
        let limits = &self.params.time_step;
        // An inlet's buffer moves at its speed from the first step, before any fluid has.
        let max_speed = self.last_report.stats.max_speed.max(self.open.max_inflow_speed());
        let mut dt = Real::INFINITY;
        let (cfl, signal) = match self.pressure.policy().cfl_signal {
            CflSignal::Acoustic(c0) => (limits.cfl, c0 + max_speed),
            CflSignal::Flow => (limits.flow_cfl, max_speed.max(limits.flow_speed_floor.unwrap_or(0.0))),
        };
        if signal > 0.0 {
            dt = dt.min(cfl * l0 / signal);
        }
        if self.params.viscous_solver == ViscousSolver::Explicit {
            for phase in &self.phases {
                let eta = phase.material.max_viscosity();
                if eta > 0.0 {
                    dt = dt.min(limits.viscous * phase.rest_density * l0 * l0 / eta);
                }
            }
            // Flow-dependent viscosities (eddy viscosity, strain-rate laws): the last step's largest.
            if self.max_kinematic_viscosity > 0.0 {
                dt = dt.min(limits.viscous * l0 * l0 / self.max_kinematic_viscosity);
            }
        }
        let g = self.params.gravity.norm();
        if g > 0.0 {
            dt = dt.min(limits.force * (l0 / g).sqrt());
        }
        if let Some(max_dt) = limits.max_dt {
            dt = dt.min(max_dt);
        }
        dt
    }

    /// Advances one step. On failure the state is put back to the last good one (that of the
    /// step's start, after its particle-set changes: the same instant); a failure that a shorter
    /// step may avoid ([`DivergenceReason::may_pass_with_a_shorter_step`]) takes the step again
    /// with half the time step, up to `health.max_step_halvings` times
    /// ([`StepReport::halvings`]), and otherwise the diagnosis is returned.
    pub fn step(&mut self) -> Result<&StepReport, Divergence> {
        let (time, step) = (self.time, self.step);
        // 1. Prepare (gates, open boundaries, locality) and 2. neighbours at x^k: every change
        // of the particle set happens here, so that the last good state need keep only the
        // columns the rest of the step changes (`StepSnapshot`). A failed step goes back to
        // the state after it, the same instant t.
        self.prepare(time);
        let (mut halvings, periodic_work) = (0, self.periodic_work);
        loop {
            self.last_good.capture(&self.particles);
            self.open.begin_step();
            let mut d = match self.advance(halvings) {
                Ok(report) => {
                    self.last_report = report;
                    return Ok(&self.last_report);
                }
                Err(d) => d,
            };
            self.roll_back(&mut d, time, step, periodic_work);
            // On a split run every process has the same diagnosis (the health check agrees),
            // so all take the step again, or none.
            if halvings < self.params.health.max_step_halvings && d.reason.may_pass_with_a_shorter_step() {
                halvings += 1;
                continue;
            }
            if halvings > 0 {
                d.detail.push_str(&format!(
                    " (also at 1/{} of the time step, halved {halvings} times: health.max_step_halvings)",
                    1u64 << halvings
                ));
            }
            return Err(d);
        }
    }

    /// Puts a failed step's state back to its start (the last good state) and points the
    /// diagnosis at the failing state's worst particle.
    fn roll_back(&mut self, d: &mut Divergence, time: Real, step: u64, periodic_work: Real) {
        if let (Some(id), None) = (d.particle, d.position)
            && let Some(i) = self.particles.id.iter().position(|&x| x == id)
        {
            d.position = Some((self.particles.position[i].x, self.particles.position[i].y));
        }
        self.last_good.restore(&mut self.particles).expect("a step changes its particle set only before the snapshot");
        // The list (and the positions it was built at) may have been rebuilt for a changed
        // particle set: rebuild it for the restored one, so that the state saved at a divergence
        // is consistent. A split run deals its restored particles out again (the halo lists were
        // those of the failed step's store).
        self.open.rollback();
        if self.split.is_some() {
            self.repartition(true);
        } else {
            self.build_neighbours();
        }
        self.time = time;
        self.step = step;
        self.periodic_work = periodic_work;
    }

    /// One step, as the stages of METHOD.md §4 (their bodies are in `stages`).
    fn advance(&mut self, halvings: u32) -> Result<StepReport, Divergence> {
        let dt = self.next_dt() * (0.5 as Real).powi(halvings as i32);
        let t = self.time;
        let gravity = self.gravity_at(t + 0.5 * dt);

        // (1 and 2, prepare and the neighbours at x^k, are in `step`.) Boundary motion.
        self.move_boundaries(t);

        // 3. Viscosity at x^k (no-slip mirror, flow-dependent viscosity when switched on), then
        // predict: u* = u + Δt/ρ (ρ g + ∇·(μ∇u) − (1 − α) ∇p^k), x* = x + Δt u*.
        self.mark_particles();
        self.mirror_wall_velocities();
        self.update_viscosity(dt);
        let viscous_iterations = self.predict(dt, gravity);

        // 4. Re-stencil at x*; 5. n* at x* (and the continuity equation's, when switched on).
        let rebuilt_at_prediction = self.restencil();
        self.refresh_predicted_number_density();
        self.evolve_number_density(dt);

        // 6. Pressure p^{k+1} from n*.
        let pressure = self.solve_pressure(dt, gravity);
        let mut pressure = self.agree(pressure)?;
        self.count_free_surface_over_processes(&mut pressure);

        // 7. Correct: u = u* − α Δt/ρ ∇p^{k+1}, x = x* + Δt u'; then shift, when switched on.
        self.correct(dt);
        let (max_shift, mean_shift) = self.shift(dt);
        self.time = t + dt;
        self.step += 1;

        // 8. Check and observe.
        let stats = self.check(gravity, dt, t)?;
        Ok(StepReport {
            dt,
            time: self.time,
            stats,
            pressure,
            rebuilt_at_prediction,
            halvings,
            viscous_iterations,
            max_shift,
            mean_shift,
        })
    }
}
