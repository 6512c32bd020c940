//! Semi-implicit pressure: a pressure Poisson equation solved with faer (METHOD.md §5).

use crate::{
    BufferPressure, CflSignal, DensityEvolution, Method, Policy, PredictedGeometry, PressureError, PressureGradient,
    PressureInput, PressureReport, PressureSolver, Spread,
};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::solvers::Solve;
use faer::matrix_free::conjugate_gradient::{CgParams, conjugate_gradient, conjugate_gradient_scratch};
use faer::prelude::*;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Par, Side};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use silt_math::{DIM_REAL, Real, Vec2};
use silt_operators::{KernelWeight, Weight, divergence};
use silt_particles::{
    CellOrder, Kind, MIN_COLUMNS_PER_TASK as MIN_COLUMNS, MIN_ENTRIES_PER_TASK as MIN_ENTRIES,
    disordered_pairs_per_row, reserve_for_rows, reserve_with_slack,
};
use std::ops::Range;

/// The linear solver of the pressure system.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub enum LinearSolver {
    /// Sparse Cholesky (LLᵀ) of the symmetric positive definite system, falling back to sparse LU
    /// when the factorisation fails (the default).
    #[default]
    Cholesky,
    /// Sparse LU with partial pivoting.
    Lu,
    /// Conjugate gradient with a Jacobi preconditioner, warm-started from the previous pressure.
    ConjugateGradient {
        /// Relative residual to reach.
        rel_tolerance: Real,
        /// Iteration limit; reaching it is a diagnosed stop.
        max_iterations: usize,
    },
}

/// Which pressure equation is solved.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum System {
    /// The MPS Laplacian with λ (METHOD.md §5), assembled and solved by `solver`, used with the
    /// eq. 4 gradient. Unstable on our hydrostatic tank and dam break so far (see the issue).
    Laplacian,
    /// The system consistent with the energy-conserving gradient, `D ρ⁻¹ Dᵀ p = (n* − n0)/(κ Δt²)`
    /// with `D = ∂n/∂x` and `κ Dᵀ p` the conservative gradient (κ = d/s0): the correction then
    /// removes the linearised density error exactly. Solved matrix-free by relaxed Jacobi with
    /// p ≥ 0 enforced in every sweep, until the mean density error left is below
    /// `density_tolerance` and no row's is above `max_density_error` (the scheme of IISPH,
    /// Ihmsen et al. 2014, written for MPS). The free surface needs no Dirichlet set: p ≥ 0
    /// takes care of it. Needs the `Conservative` gradient.
    Consistent {
        /// Mean |n − n0|/n0 to reach (1e-3 is usual).
        density_tolerance: Real,
        /// Largest |n − n0|/n0 a row may keep (default 0.01), over the rows the mean counts:
        /// a mean alone lets a few rows stay compressed by several percent. Measured on the dam
        /// break (l0 0.02 m, flow CFL 0.4): at a mean of 1e-3 the largest row error after the
        /// solve was 2 % (median over the steps) and up to 18 %, and a run diverged at 0.5 s on
        /// a particle inside the column squeezed to n/n0 = 1.75; with this bound at 0.01 it
        /// ran to its end, at 6.0 products per step against 4.1 (at 1e-4 and no bound, 9.7).
        #[serde(default = "default_max_density_error")]
        max_density_error: Real,
        /// Limit on the products with the system's matrix (sweeps or conjugate-gradient
        /// iterations); reaching it is not an error, the report says how far it got.
        max_iterations: usize,
        /// How it is solved (default `Jacobi`).
        #[serde(default)]
        iteration: ConsistentIteration,
    },
}

/// How the consistent system is solved with p ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum ConsistentIteration {
    /// Relaxed Jacobi (ω = 0.5) with p ≥ 0 enforced in every sweep (IISPH's scheme); the
    /// default until the Chebyshev iteration.
    Jacobi,
    /// Conjugate gradient with a Jacobi preconditioner on the rows that carry pressure (the
    /// active set: p > 0 or still compressed, from the warm start); negative pressures are then
    /// clamped, the set updated and the gradient restarted until the density error is below the
    /// tolerance. Its iteration count grows more slowly with resolution than Jacobi's sweeps: on
    /// the dam break at l0 0.02 m, 0.6 s, 19.5 products with the matrix per step against 30.9
    /// sweeps, 20 % less time. Not the default: it converges what Jacobi's sweeps leave, and
    /// that is what damped the density-invariance source's step-to-step pressure noise (quick
    /// validation: hydrostatic bottom-pressure noise 15 % of ρgH against 0.13 %) and the
    /// near-constant pressure mode of a closed channel (Bingham Poiseuille velocity error 6.6 %
    /// against 1.6 %), while the dam-break front speed improves (0.13 % against 2.0 %).
    ConjugateGradient,
    /// MPRGP (modified proportioning with reduced gradient projections, Dostál & Schöberl 2005):
    /// conjugate gradient on the rows that carry pressure, for the bound p ≥ 0 as a whole. A step
    /// that would make a pressure negative stops at the bound and is followed by one projected
    /// gradient step (which may release several rows at once); rows at p = 0 that the residual
    /// wants compressed are brought back by proportioning steps when their share of the gradient
    /// grows. The active set is thus found inside the iteration rather than by restarts, so that
    /// the gradient never solves for tension it then clamps. Jacobi-scaled (the bound is kept
    /// by diagonal scaling), at most two products with the matrix per iteration.
    ///
    /// Measured: on a lattice block half compressed, half expanded, 82 products against 791
    /// Jacobi sweeps to the same complementary solution; on the landslide (l0 0.015 m, to 0.1 s,
    /// mixed source, tolerance 1e-5) 12.7 products per step (Jacobi 77); on the dam break
    /// (l0 0.02 m, mixed source, 1e-5) it runs to 1 s where the restarted conjugate gradient
    /// stalls at its limit and lets a particle through the floor at step 15, but at 147 products
    /// per step (Jacobi 119): the free surface's many rows at p ≈ 0 make nearly every step an
    /// expansion. Not the default: with the density-invariance source a converged solve pumps,
    /// by this iteration as by the conjugate gradient (quick validation: hydrostatic
    /// bottom-pressure noise 26 % of ρgH against Jacobi's 0.13 %, Bingham Poiseuille velocity
    /// error 6.8 % against 1.6 %), and the mixed source that does not pump slows the dam-break
    /// front (speed error 5.8 % against 2.0 %, Lobovsky surge arrival 12.7 % late against 2.9 %).
    /// The landslide and jet-scour cases, deep still water with no dry front, run it with the
    /// mixed source under PPE (their scenes' `ppe`): 20 to 30 products per step where Jacobi
    /// takes 100 to 200 sweeps.
    ///
    /// # References
    /// Dostál, Z., Schöberl, J. (2005). Minimizing quadratic functions subject to bound
    /// constraints with the rate of convergence and finite termination. Computational
    /// Optimization and Applications 30, 23–43. doi:10.1007/s10589-005-4557-7
    Proportioning,
    /// Chebyshev iteration (Jacobi-preconditioned) with p ≥ 0 enforced in every step: the cost
    /// of a Jacobi sweep per step (one product with the matrix, no inner products), but its
    /// polynomial damps the whole spectrum of `diag⁻¹ A` from 1/100 of its top (4, the bound
    /// the ω = 0.5 sweeps rely on) up, where a relaxed sweep damps only the top. The default, at
    /// a density tolerance of 1.5e-5.
    ///
    /// Measured against the former default, Jacobi at 1e-4: hydrostatic tank (l0 0.025 m, 2 s)
    /// bottom-pressure noise 0.39 % of ρgH against 0.55 %, at 68 products per step against 130
    /// sweeps; dam break (l0 0.02 m to 1 s) 20.6 products per step against 22.0 sweeps. Quick
    /// validation: two-layer observed order 1.33 against 0.54, Lobovsky sensor-2 mean after
    /// arrival 8.8 % off against 20 %; but the sensor-1 mean 11.8 % against 5.6 % (a median of
    /// three realisations 1.3 to 13 % apart) and the sensor-1 peak 217 % against 115 %, the
    /// dam-break front speed 0.89 % against 0.35 %. With the density-invariance source it pumps far less
    /// than the conjugate gradient and MPRGP (hydrostatic noise at a tolerance of 1e-4: 1.25 %
    /// against 11 % and 27 %; what differs: it is a fixed polynomial in the matrix, like the
    /// sweeps, with no step lengths from inner products that the clamped rows can upset), but
    /// that 1.25 % is why the tolerance is tighter. 2e-5 costs what Jacobi did on the dam break but moved the
    /// two-layer water probe to 2.5 % off (its tolerance 2 %; that probe's mean over a second
    /// moves by 2–3 % from one second to the next of the same run, under either iteration).
    #[default]
    Chebyshev,
}

impl Default for System {
    /// `Consistent` with a density tolerance of 1.5e-5 and at most 200 products, by the Chebyshev
    /// iteration: the form that is stable on the shipped cases.
    fn default() -> Self {
        System::Consistent {
            density_tolerance: 1.5e-5,
            max_density_error: default_max_density_error(),
            max_iterations: 200,
            iteration: ConsistentIteration::Chebyshev,
        }
    }
}

/// The default bound on a row's density error left by the consistent solve, 1 %.
pub fn default_max_density_error() -> Real {
    0.01
}

/// When the consistent system's iteration stops: the mean density error left below `mean` and
/// no row's above `max`.
#[derive(Clone, Copy, Debug)]
struct Stop {
    mean: Real,
    max: Real,
    /// A summed |residual| times this is the mean density error.
    to_mean: Real,
    /// A row's |residual| times this is its density error.
    to_row: Real,
}

impl Stop {
    /// Whether the residuals summing to `sum`, whose largest is `largest()`, are small enough
    /// (the largest is looked for only once the mean is met); returns the mean error too.
    fn met(&self, sum: Real, largest: impl FnOnce() -> Real) -> (bool, Real) {
        let error = sum * self.to_mean;
        (error < self.mean && largest() * self.to_row <= self.max, error)
    }
}

/// The right-hand side of the pressure equation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub enum Source {
    /// Density invariance, `(n0 − n*_i)/(n0 Δt²)` (Koshizuka & Oka 1996). The default.
    #[default]
    DensityInvariance,
    /// Velocity divergence plus a share of density invariance (Tanaka & Masunaga 2010):
    /// `∇·u*/Δt + γ (n0 − n*_i)/(n0 Δt²)`. In the `Consistent` system its counterpart is
    /// `(Δt ṅ*_i + γ (n*_i − n0)) / (κ Δt²)`, with `ṅ*` the rate at which u* changes `n` at x*
    /// (`D u*`): the correction stops the compression and removes a share γ of the density error,
    /// and the solve starts from the whole last pressure. Measured with γ = 0.05: on the
    /// hydrostatic tank (l0 0.02 m, 2 s) the conjugate gradient at a tolerance of 1e-6 takes 8.3
    /// products per step (the default, 132 sweeps) for a bottom pressure 0.05 % off with 0.03 %
    /// noise (−0.35 %, 0.18 %); but on the dam break (l0 0.05 m) it diverges at 0.3 s, the
    /// gradient at its iteration limit, and Jacobi takes 74 sweeps per step. Not the default.
    Mixed {
        /// γ, the weight of the density-invariance part (0.01 to 0.1 is usual).
        density_weight: Real,
    },
}

/// Parameters of the semi-implicit (PPE) method.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpeParams {
    /// Pressure equation (default `Consistent(density_tolerance: 1.5e-5, max_iterations: 200, iteration: Chebyshev)`).
    #[serde(default)]
    pub system: System,
    /// Linear solver of the `Laplacian` system (default `Cholesky`).
    #[serde(default)]
    pub solver: LinearSolver,
    /// Source term (default `DensityInvariance`).
    #[serde(default)]
    pub source: Source,
    /// β: a fluid particle with n* < β n0 is on the free surface (default 0.97).
    #[serde(default = "default_beta")]
    pub free_surface_threshold: Real,
    /// A fluid particle with n* < n0 whose neighbourhood is lopsided, |Σ_j e_ij w_ij| / n0 above
    /// this, is on the free surface too (default 0.2; an interior lattice particle has 0, one on a
    /// flat surface about 0.4): number density alone misses surface particles slightly squeezed by
    /// a splash or a wall. Compressed particles (n* ≥ n0) always carry pressure.
    #[serde(default = "default_asymmetry")]
    pub free_surface_asymmetry: Real,
    /// Clamp negative pressure to zero after the solve (default true).
    #[serde(default = "default_true")]
    pub clamp_negative: bool,
    /// Relaxation γ_s ∈ (0, 1] of the density-invariance source (default 1): the correction then
    /// removes only this share of the density error per step, which damps the short-wavelength
    /// overshoot of the MPS projection.
    #[serde(default = "default_one")]
    pub source_relaxation: Real,
}

fn default_one() -> Real {
    1.0
}

fn default_beta() -> Real {
    0.97
}
fn default_asymmetry() -> Real {
    0.2
}
fn default_true() -> bool {
    true
}

impl PpeParams {
    /// The semi-implicit method's policy: no sound speed (the CFL condition is on the flow
    /// speed, artificial viscosity takes the scene's signal speed), the gradient its system is
    /// consistent with (conservative for the default system, eq. 4 for the λ-Laplacian one),
    /// and buffers are wall rows of its system.
    pub fn policy(&self) -> Policy {
        Policy {
            method: Method::Ppe,
            cfl_signal: CflSignal::Flow,
            artificial_viscosity_speed: None,
            default_gradient: match self.system {
                System::Consistent { .. } => PressureGradient::Conservative,
                System::Laplacian => PressureGradient::MinStabilised,
            },
            buffer_pressure: BufferPressure::SolvedAsWall,
            dummies_carry_pressure: false,
            density_evolution: DensityEvolution::Positions,
            compression_weight: false,
        }
    }
}

impl Default for PpeParams {
    fn default() -> Self {
        Self {
            system: System::default(),
            solver: LinearSolver::default(),
            source: Source::default(),
            free_surface_threshold: default_beta(),
            free_surface_asymmetry: default_asymmetry(),
            clamp_negative: true,
            source_relaxation: 1.0,
        }
    }
}

/// The assembled system `A p = b` over the unknown particles (fluid and wall, not on the free
/// surface): `A_ii = Σ_j c_ij`, `A_ij = −c_ij`, `c_ij = (2d/(λ n0)) · 2/(ρ_i + ρ_j) · w_ij`
/// (the MPS Laplacian with the harmonic mean of 1/ρ), so that `−⟨∇·(1/ρ ∇p)⟩ = −source`.
/// Free-surface particles are Dirichlet (p = 0); dummy particles are not in the system (their
/// layer only completes n of the wall particles).
#[derive(Debug, Default)]
pub struct Assembly {
    /// Unknown index of each particle, or `u32::MAX`.
    pub unknown_of: Vec<u32>,
    /// Particle index of each unknown.
    pub particle_of: Vec<u32>,
    /// Matrix entries (both triangles).
    pub triplets: Vec<Triplet<usize, usize, Real>>,
    /// Right-hand side.
    pub rhs: Vec<Real>,
    /// Free-surface flag of each particle.
    pub free_surface: Vec<bool>,
}

const NOT_UNKNOWN: u32 = u32::MAX;

impl Assembly {
    /// Marks the free surface: fluid particles with n* < β n0 or a lopsided neighbourhood, and
    /// wall particles with n* < β n0 (walls facing air). Returns the number of fluid and wall
    /// particles marked.
    pub fn detect_free_surface(&mut self, input: &PressureInput<'_>, params: &PpeParams) -> usize {
        let s = &input.stencil;
        let n0 = s.reference.n0;
        let r_e = s.weight.influence_radius();
        let n = input.kind.len();
        self.free_surface.clear();
        self.free_surface.extend((0..n).map(|i| {
            // Wall particles facing air (n* < β n0) are Dirichlet too; the lopsidedness test is
            // for fluid only, since a wall particle's neighbourhood is lopsided by construction.
            match input.kind[i] {
                Kind::Dummy => return false,
                Kind::Wall => return input.number_density[i] < params.free_surface_threshold * n0,
                Kind::Fluid => {}
            }
            if input.number_density[i] < params.free_surface_threshold * n0 {
                return true;
            }
            // A compressed particle must carry pressure, however lopsided: otherwise surface
            // particles squeezed together would have nothing keeping them apart.
            if input.number_density[i] >= n0 {
                return false;
            }
            let xi = s.positions[i];
            let mut moment = Vec2::zeros();
            for &j in s.neighbours.of(i) {
                let x_ij = s.neighbours.separation(xi, s.positions[j as usize]);
                let r = x_ij.norm();
                if r > 0.0 && r < r_e {
                    moment += x_ij * (s.weight.weight(r) / r);
                }
            }
            moment.norm() / n0 > params.free_surface_asymmetry
        }));
        self.free_surface.iter().filter(|&&f| f).count()
    }

    /// Assembles matrix and right-hand side; `divergence_scratch` is reused for the mixed source.
    pub fn assemble(&mut self, input: &PressureInput<'_>, params: &PpeParams, divergence_scratch: &mut Vec<Real>) {
        let s = &input.stencil;
        let (n0, lambda) = (s.reference.n0, s.reference.lambda);
        let r_e = s.weight.influence_radius();
        let n = input.kind.len();
        self.unknown_of.clear();
        self.particle_of.clear();
        for i in 0..n {
            if input.kind[i] != Kind::Dummy && !self.free_surface[i] && input.prescribed_at(i).is_none() {
                self.unknown_of.push(self.particle_of.len() as u32);
                self.particle_of.push(i as u32);
            } else {
                self.unknown_of.push(NOT_UNKNOWN);
            }
        }
        if let Source::Mixed { .. } = params.source {
            divergence_scratch.resize(n, 0.0);
            divergence(s, input.velocity, divergence_scratch);
        }
        let dt = input.dt;
        let scale = 2.0 * DIM_REAL / (lambda * n0);
        self.triplets.clear();
        self.rhs.clear();
        for (row, &i) in self.particle_of.iter().enumerate() {
            let i = i as usize;
            let xi = s.positions[i];
            let mut diagonal = 0.0;
            // Known neighbours (prescribed pressure) move to the right-hand side.
            let mut known = 0.0;
            for &j in s.neighbours.of(i) {
                let j = j as usize;
                if input.kind[j] == Kind::Dummy {
                    continue;
                }
                let r = s.neighbours.separation(xi, s.positions[j]).norm();
                if r <= 0.0 || r >= r_e {
                    continue;
                }
                let c = scale * 2.0 / (input.rest_density[i] + input.rest_density[j]) * s.weight.weight(r);
                diagonal += c;
                let col = self.unknown_of[j];
                if col != NOT_UNKNOWN {
                    self.triplets.push(Triplet::new(row, col as usize, -c));
                } else if let Some(value) = input.prescribed_at(j) {
                    known += c * value;
                }
            }
            self.triplets.push(Triplet::new(row, row, diagonal));
            let density_source = params.source_relaxation * (n0 - input.number_density[i]) / (n0 * dt * dt);
            let source = match params.source {
                Source::DensityInvariance => density_source,
                Source::Mixed { density_weight } => divergence_scratch[i] / dt + density_weight * density_source,
            };
            self.rhs.push(-source + known);
        }
    }
}

/// The semi-implicit pressure solver: free-surface detection, pairwise assembly and a faer solve.
///
/// # References
/// Koshizuka, S. & Oka, Y. (1996). Nucl. Sci. Eng. 123, 421–434 (MPS projection, density
/// invariance); Shao, S. & Lo, E. Y. M. (2003). Adv. Water Resour. 26, 787–800 (ISPH);
/// Tanaka, M. & Masunaga, T. (2010). J. Comput. Phys. 229, 4279–4290 (mixed source).
#[derive(Debug)]
pub struct SemiImplicit {
    params: PpeParams,
    assembly: Assembly,
    divergence: Vec<Real>,
    diagonal_inverse: Vec<Real>,
    matrix_free: MatrixFree,
}

impl SemiImplicit {
    /// The solver for these parameters.
    pub fn new(params: PpeParams) -> Self {
        Self {
            params,
            assembly: Assembly::default(),
            divergence: Vec::new(),
            diagonal_inverse: Vec::new(),
            matrix_free: MatrixFree::default(),
        }
    }

    /// The last assembly (for tests and diagnostics).
    pub fn assembly(&self) -> &Assembly {
        &self.assembly
    }
}

fn relative_residual(a: &SparseColMat<usize, Real>, x: &Col<Real>, b: &Col<Real>) -> Real {
    let b_norm = b.norm_l2();
    if b_norm == 0.0 {
        return (a * x).norm_l2();
    }
    (&(a * x) - b).norm_l2() / b_norm
}

/// Rows per block of the pair cache and per parallel task of the row loops.
const ROWS_PER_BLOCK: usize = 256;

/// Blocks per rayon work item of the solver's products: a small system's product takes
/// microseconds, less than waking another thread for it, and each iteration runs several (see
/// [`silt_particles::MIN_ENTRIES_PER_TASK`], the vector updates' and sums' counterparts).
const MIN_BLOCKS: usize = 4;

/// The rows a consistent solve sums over and how: the particles of `order` column by column,
/// each column's in its canonical order, the columns in order (from zero, one after the other),
/// over this process's own columns and then, on a split run, over every process's. A sum, and
/// hence the iteration count, is then the same whatever the thread count, the store's order and
/// the number of processes. On a split run the halo copies' entries of a vector are overwritten
/// by their owners' before a product reads them (`refresh`).
struct Rows<'a, 's> {
    order: CellOrder<'a>,
    columns: Range<usize>,
    spread: Option<&'s mut dyn Spread>,
}

impl<'a, 's> Rows<'a, 's> {
    fn new(order: CellOrder<'a>, spread: Option<&'s mut dyn Spread>) -> Self {
        let columns = spread.as_ref().map_or(0..order.n_columns(), |s| s.own_columns());
        Self { order, columns, spread }
    }

    /// `Σ_k term(k)` of `W` quantities at once over the rows; `partial` is reused scratch.
    fn sums<const W: usize>(&mut self, partial: &mut Vec<Real>, term: impl Fn(usize) -> [Real; W] + Sync) -> [Real; W] {
        let order = self.order;
        partial.resize(self.columns.len() * W, 0.0);
        partial.par_chunks_mut(W).zip(self.columns.clone().into_par_iter()).with_min_len(MIN_COLUMNS).for_each(
            |(out, c)| {
                let mut acc = [0.0; W];
                for &i in order.column(c) {
                    let t = term(i as usize);
                    for (a, t) in acc.iter_mut().zip(t) {
                        *a += t;
                    }
                }
                out.copy_from_slice(&acc);
            },
        );
        let mut sums = [0.0; W];
        match self.spread.as_deref_mut() {
            Some(spread) => spread.column_sums(partial, W, &mut sums),
            None => {
                for column in partial.chunks_exact(W) {
                    for (s, v) in sums.iter_mut().zip(column) {
                        *s += v;
                    }
                }
            }
        }
        sums
    }

    /// `min_k term(k)` over the rows (∞ for none).
    fn min(&mut self, term: impl Fn(usize) -> Real + Sync) -> Real {
        let order = self.order;
        let local = self
            .columns
            .clone()
            .into_par_iter()
            .with_min_len(MIN_COLUMNS)
            .map(|c| order.column(c).iter().map(|&i| term(i as usize)).fold(Real::INFINITY, Real::min))
            .reduce(|| Real::INFINITY, Real::min);
        match self.spread.as_deref_mut() {
            Some(spread) => -spread.max(-local),
            None => local,
        }
    }

    /// `max_k term(k)` over the rows (−∞ for none).
    fn max(&mut self, term: impl Fn(usize) -> Real + Sync) -> Real {
        -self.min(|k| -term(k))
    }

    /// On a split run, the halo copies' entries of `values` take their owners'.
    fn refresh(&mut self, values: &mut [Real]) {
        if let Some(spread) = self.spread.as_deref_mut() {
            spread.refresh(values);
        }
    }
}

/// One neighbour pair of the consistent system: `g = −w'(r)/r · x_ij`, the pair's share of
/// `∂n_i/∂x_j` with its sign. Stored in single precision: the sweeps stream the pairs from
/// memory, and a relative perturbation of 1e-7 in the matrix is far below the solve's tolerance
/// (the sums are in double precision).
#[derive(Clone, Copy, Debug)]
struct Pair {
    g: [f32; 2],
    j: u32,
}

impl Pair {
    #[inline]
    fn g(&self) -> Vec2 {
        Vec2::new(Real::from(self.g[0]), Real::from(self.g[1]))
    }
}

/// The pairs of `ROWS_PER_BLOCK` rows: for row `k` of the block, `pairs[start[k]..movable[k]]`
/// are the neighbours that take part in the pressure gradient (fluid and wall) and
/// `pairs[movable[k]..start[k + 1]]` the dummies, which only complete `n`.
#[derive(Debug, Default)]
struct PairBlock {
    start: Vec<u32>,
    movable: Vec<u32>,
    pairs: Vec<Pair>,
    /// Per row, Σ_j g over all its pairs (movable and dummy): what the row's own displacement
    /// changes `n_k` by, so that a product reads only the movable pairs. Single precision, as
    /// the pairs are.
    g_sum: Vec<[f32; 2]>,
    /// A row's dummy pairs while its movable ones are gathered.
    dummies: Vec<Pair>,
}

/// Scratch of the matrix-free consistent solve. The pair geometry is computed once per solve and
/// read by every sweep, which then costs two streaming passes over the pairs.
#[derive(Debug, Default)]
struct MatrixFree {
    blocks: Vec<PairBlock>,
    active: Vec<bool>,
    diag: Vec<Real>,
    rhs: Vec<Real>,
    displacement: Vec<Vec2>,
    /// A Jacobi sweep's share of the density error, per row.
    row_error: Vec<Real>,
    /// Per-column partial sums (see `Rows::sums`).
    partial: Vec<Real>,
    /// The conjugate gradient's vectors (residual, preconditioned residual, direction, product)
    /// and the rows it iterates on.
    cg: [Vec<Real>; 4],
    in_set: Vec<bool>,
    /// √diag on the active rows (0 elsewhere): MPRGP's scaling.
    scale: Vec<Real>,
    /// Rows the pairs were cached for by the last solve (0: none, or the solve failed).
    prepared_rows: usize,
    /// Where (the positions' address and length) the pairs were cached for the next solve, with
    /// its n*: a solve at other positions prepares its own.
    ahead: Option<(usize, usize)>,
    /// κ = d/s0 of the cached pairs: the conservative gradient is κ Σ_j g_ij (p_i + p_j).
    kappa: Real,
}

impl PairBlock {
    /// Caches the pairs of the rows from `first` on (as many as `diag` has) and their Jacobi
    /// diagonals (see `MatrixFree::prepare`); with `NUMBER_DENSITY`, also each row's
    /// `Σ_j w_ij` in `number_density`.
    #[inline(always)]
    fn prepare<W: Weight, const NUMBER_DENSITY: bool>(
        &mut self,
        geometry: &PredictedGeometry<'_>,
        weight: W,
        first: usize,
        diag: &mut [Real],
        number_density: &mut [Real],
        pairs_per_row: Real,
    ) {
        let s = &geometry.stencil;
        let kind = geometry.kind;
        let r_e = weight.influence_radius();
        // The test of `Stencil::for_each_neighbour_within`, so that the pairs are the number
        // density's.
        let r_e2 = r_e * r_e;
        // One density: its inverse once, not a division per pair (the same bits).
        let uniform_inverse = geometry.uniform_density.map(|rho| 1.0 / rho);
        let w_inv = |k: usize| match (kind[k], uniform_inverse) {
            (Kind::Fluid, Some(inverse)) => inverse,
            (Kind::Fluid, None) => 1.0 / geometry.rest_density[k],
            _ => 0.0,
        };
        let near = 1.5 * s.reference.particle_spacing;
        self.start.clear();
        self.movable.clear();
        self.g_sum.clear();
        self.pairs.clear();
        reserve_for_rows(&mut self.pairs, diag.len(), pairs_per_row);
        for (k, d) in diag.iter_mut().enumerate() {
            let i = first + k;
            self.start.push(self.pairs.len() as u32);
            let xi = s.positions[i];
            // A dummy particle has no row (its pressure is not solved for) and no
            // displacement, and no other row reads its pairs: none are cached.
            if kind[i] == Kind::Dummy {
                self.movable.push(self.pairs.len() as u32);
                self.g_sum.push([0.0; 2]);
                *d = 0.0;
                if NUMBER_DENSITY {
                    let mut n_i = 0.0;
                    for &j in s.neighbours.of(i) {
                        let x_ij = s.neighbours.separation(xi, s.positions[j as usize]);
                        let r2 = x_ij.x * x_ij.x + x_ij.y * x_ij.y;
                        if r2 < r_e2 && r2 > 0.0 {
                            n_i += weight.weight(r2.sqrt());
                        }
                    }
                    number_density[k] = n_i;
                }
                continue;
            }
            self.dummies.clear();
            let (mut self_term, mut sum, mut n_i) = (Vec2::zeros(), 0.0, 0.0);
            let (mut fluid_near, mut moving_boundary) = (false, false);
            for &j in s.neighbours.of(i) {
                let x_ij = s.neighbours.separation(xi, s.positions[j as usize]);
                let r2 = x_ij.x * x_ij.x + x_ij.y * x_ij.y;
                if r2 < r_e2 && r2 > 0.0 {
                    let r = r2.sqrt();
                    let (w, slope) = weight.weight_and_slope_at(r);
                    if NUMBER_DENSITY {
                        n_i += w;
                    }
                    let kind_j = kind[j as usize];
                    fluid_near |= kind_j == Kind::Fluid && r < near;
                    moving_boundary |= kind_j != Kind::Fluid && geometry.velocity[j as usize] != Vec2::zeros();
                    let g = x_ij * -slope;
                    let pair = Pair { g: [g.x as f32, g.y as f32], j };
                    if kind_j == Kind::Dummy {
                        reserve_with_slack(&mut self.dummies, 1);
                        self.dummies.push(pair);
                    } else {
                        reserve_with_slack(&mut self.pairs, 1);
                        self.pairs.push(pair);
                        self_term += g;
                        sum += w_inv(j as usize) * g.norm_squared();
                    }
                }
            }
            if NUMBER_DENSITY {
                number_density[k] = n_i;
            }
            self.movable.push(self.pairs.len() as u32);
            let g_sum = self.dummies.iter().fold(self_term, |sum, pair| sum + pair.g());
            self.g_sum.push([g_sum.x as f32, g_sum.y as f32]);
            reserve_with_slack(&mut self.pairs, self.dummies.len());
            self.pairs.extend_from_slice(&self.dummies);
            // A wall particle beside moving boundary particles (an inflow buffer sliding
            // along the bed, a moving gate) with no fluid particle within 1.5 l0: its n*
            // changes with motion no pressure can undo, and the weak coupling of its row
            // turned that into 12 kPa under our test channel's inlet within two steps.
            // It gets no row (p = 0).
            let weak = kind[i] == Kind::Wall && moving_boundary && !fluid_near;
            *d = if weak { 0.0 } else { w_inv(i) * self_term.norm_squared() + sum };
        }
        self.start.push(self.pairs.len() as u32);
    }

    /// Row `k` of the block's (movable, dummy) pairs.
    #[inline(always)]
    fn row(&self, k: usize) -> (&[Pair], &[Pair]) {
        let (start, movable, end) = (self.start[k] as usize, self.movable[k] as usize, self.start[k + 1] as usize);
        (&self.pairs[start..movable], &self.pairs[movable..end])
    }

    /// Row `k`'s movable pairs and the sum of all its pairs' g.
    #[inline(always)]
    fn movable_row(&self, k: usize) -> (&[Pair], Vec2) {
        let (start, movable) = (self.start[k] as usize, self.movable[k] as usize);
        let [x, y] = self.g_sum[k];
        (&self.pairs[start..movable], Vec2::new(Real::from(x), Real::from(y)))
    }
}

/// `Σ_j g_kj ⊙ field_j` over `pairs` (component by component), in two interleaved sums so that
/// the additions do not wait on one another.
#[inline(always)]
fn gathered(pairs: &[Pair], field: &[Vec2]) -> Vec2 {
    let (mut even, mut odd) = (Vec2::zeros(), Vec2::zeros());
    let mut twos = pairs.chunks_exact(2);
    for two in &mut twos {
        even += two[0].g().component_mul(&field[two[0].j as usize]);
        odd += two[1].g().component_mul(&field[two[1].j as usize]);
    }
    for pair in twos.remainder() {
        even += pair.g().component_mul(&field[pair.j as usize]);
    }
    even + odd
}

/// `D` applied to a displacement field at a row with these movable pairs, the sum `g_sum` of
/// all its pairs' g and displacement `d_k`: the change of `n_k`,
/// `Σ_j g_kj · (d_k − d_j) = g_sum · d_k − Σ_movable g_kj · d_j`. Dummies count through
/// `g_sum`: their (zero) displacement still changes `n_k`.
#[inline(always)]
fn pair_divergence(movable: &[Pair], g_sum: Vec2, d_k: Vec2, displacement: &[Vec2]) -> Real {
    let gathered = gathered(movable, displacement);
    g_sum.dot(&d_k) - (gathered.x + gathered.y)
}

impl MatrixFree {
    /// Row `i`'s (movable, dummy) pairs.
    #[inline]
    fn row(&self, i: usize) -> (&[Pair], &[Pair]) {
        self.blocks[i / ROWS_PER_BLOCK].row(i % ROWS_PER_BLOCK)
    }

    /// `f(i, movable, dummies, out_i)` for every row of `out`, block by block (a block's rows
    /// in one task, each block's pairs looked up once).
    #[inline(always)]
    fn each_row<T: Send>(&self, out: &mut [T], f: impl Fn(usize, &[Pair], &[Pair], &mut T) + Sync) {
        let n_blocks = out.len().div_ceil(ROWS_PER_BLOCK);
        out.par_chunks_mut(ROWS_PER_BLOCK)
            .zip(self.blocks[..n_blocks].par_iter())
            .enumerate()
            .with_min_len(MIN_BLOCKS)
            .for_each(|(b, (chunk, block))| {
                for (k, o) in chunk.iter_mut().enumerate() {
                    let (movable, dummies) = block.row(k);
                    f(b * ROWS_PER_BLOCK + k, movable, dummies, o);
                }
            });
    }

    /// Caches the pairs inside r_e and the Jacobi diagonal `W_i |Σ_j g_ij|² + Σ_j W_j |g_ij|²`
    /// (W = 1/ρ for fluid, 0 for boundaries; movable pairs only), in one pass over the
    /// neighbours; rows without a movable neighbour get a zero diagonal (no row of the system;
    /// see `mark_active`). With `number_density`, the same pass writes every particle's
    /// `Σ_j w_ij` there, the sums of `silt_operators::number_density` in its order.
    fn prepare(&mut self, geometry: &PredictedGeometry<'_>, number_density: Option<&mut [Real]>) {
        let n = geometry.kind.len();
        let n_blocks = n.div_ceil(ROWS_PER_BLOCK);
        self.blocks.resize_with(n_blocks.max(self.blocks.len()), PairBlock::default);
        self.diag.resize(n, 0.0);
        // Each block sized for the disordered count from the first solve (which sees a lattice),
        // as the neighbour list is, so that it does not grow once the flow has disordered.
        let s = &geometry.stencil;
        let pairs_per_row = disordered_pairs_per_row(s.weight.influence_radius(), s.reference.particle_spacing);
        self.prepared_rows = n;
        self.kappa = DIM_REAL / s.reference.s0;
        // The kernel chosen once, not per pair: its radius and constants stay in registers.
        match s.weight {
            KernelWeight::Koshizuka1996(weight) => self.prepare_blocks(geometry, weight, number_density, pairs_per_row),
            KernelWeight::Wendland1995(weight) => self.prepare_blocks(geometry, weight, number_density, pairs_per_row),
        }
    }

    /// `prepare`'s blocks with the kernel `weight`.
    fn prepare_blocks<W: Weight>(
        &mut self,
        geometry: &PredictedGeometry<'_>,
        weight: W,
        number_density: Option<&mut [Real]>,
        pairs_per_row: Real,
    ) {
        let n = geometry.kind.len();
        let n_blocks = n.div_ceil(ROWS_PER_BLOCK);
        let blocks = self.blocks[..n_blocks].par_iter_mut().zip(self.diag.par_chunks_mut(ROWS_PER_BLOCK));
        match number_density {
            Some(out) => {
                assert_eq!(out.len(), n, "one number density per particle");
                blocks.zip(out.par_chunks_mut(ROWS_PER_BLOCK)).enumerate().for_each(|(b, ((block, diag), out))| {
                    block.prepare::<W, true>(geometry, weight, b * ROWS_PER_BLOCK, diag, out, pairs_per_row)
                })
            }
            None => blocks.enumerate().for_each(|(b, (block, diag))| {
                block.prepare::<W, false>(geometry, weight, b * ROWS_PER_BLOCK, diag, &mut [], pairs_per_row)
            }),
        }
    }

    /// The rows of the system: a nonzero diagonal and no prescribed pressure.
    fn mark_active(&mut self, input: &PressureInput<'_>) {
        self.active.clear();
        self.active.extend(self.diag.iter().enumerate().map(|(i, &d)| d > 0.0 && input.prescribed_at(i).is_none()));
    }

    /// The displacement `W Dᵀ v` of every fluid particle (zero for the others).
    fn displace(&self, input: &PressureInput<'_>, v: &[Real], displacement: &mut Vec<Vec2>) {
        displacement.resize(input.kind.len(), Vec2::zeros());
        self.each_row(displacement, |i, movable, _, out| {
            *out = Vec2::zeros();
            if input.kind[i] != Kind::Fluid {
                return;
            }
            let v_i = v[i];
            // Two interleaved sums, so that the additions do not wait on one another.
            let (mut even, mut odd) = (Vec2::zeros(), Vec2::zeros());
            let mut twos = movable.chunks_exact(2);
            for two in &mut twos {
                even += two[0].g() * (v_i + v[two[0].j as usize]);
                odd += two[1].g() * (v_i + v[two[1].j as usize]);
            }
            for pair in twos.remainder() {
                even += pair.g() * (v_i + v[pair.j as usize]);
            }
            *out = (even + odd) / input.rest_density[i];
        });
    }

    /// The conservative gradient `κ Σ_j g_ij (p_i + p_j)` over row `i`'s movable pairs for the
    /// fluid rows (zero elsewhere), from the cache; false if it holds no rows of this length.
    fn conservative_gradient(&self, fluid: &[bool], pressure: &[Real], out: &mut [Vec2]) -> bool {
        if self.prepared_rows == 0 || self.prepared_rows != out.len() || pressure.len() != out.len() {
            return false;
        }
        self.each_row(out, |i, movable, _, gradient| {
            *gradient = Vec2::zeros();
            if !fluid[i] {
                return;
            }
            let p_i = pressure[i];
            let mut sum = Vec2::zeros();
            for pair in movable {
                sum += pair.g() * (p_i + pressure[pair.j as usize]);
            }
            *gradient = sum * self.kappa;
        });
        true
    }

    /// Row `k` of `D` applied to a displacement field: the change of `n_k`. Dummies count here:
    /// their (zero) displacement still changes `n_k`.
    #[inline]
    fn divergence_at(&self, k: usize, displacement: &[Vec2]) -> Real {
        let (movable, g_sum) = self.blocks[k / ROWS_PER_BLOCK].movable_row(k % ROWS_PER_BLOCK);
        pair_divergence(movable, g_sum, displacement[k], displacement)
    }

    /// Row `k` of `D` applied to a velocity field: the rate `ṅ_k` [1/s] at which the motion
    /// changes `n_k`, every neighbour (dummies too) moving at its own velocity.
    #[inline]
    fn rate_at(&self, k: usize, velocity: &[Vec2]) -> Real {
        let (movable, dummies) = self.row(k);
        let u_k = velocity[k];
        movable.iter().chain(dummies).map(|pair| pair.g().dot(&(u_k - velocity[pair.j as usize]))).sum()
    }

    /// `out_k = (D W Dᵀ v)_k` on the rows in `rows` (0 elsewhere), from the cached pairs.
    fn product(&mut self, input: &PressureInput<'_>, v: &[Real], rows: &[bool], out: &mut [Real]) {
        let mut displacement = std::mem::take(&mut self.displacement);
        self.displace(input, v, &mut displacement);
        self.each_row(out, |k, _, _, o| {
            *o = if rows[k] { self.divergence_at(k, &displacement) } else { 0.0 };
        });
        self.displacement = displacement;
    }
}

/// Upper end of the spectrum of `diag⁻¹ A` the Chebyshev iteration is built for: 2/ω of the
/// relaxed Jacobi sweeps (ω = 0.5), which diverge above it, so it is the bound the Jacobi
/// iteration already relied on. Measured (power iteration, Rayleigh quotient): up to 3.49 on the
/// dam break at l0 0.02 m (Koshizuka kernel), 2.68 on the hydrostatic tank (Wendland).
const CHEBYSHEV_MAX_EIGENVALUE: Real = 4.0;
/// The Chebyshev polynomial damps the spectrum from `max / ratio` up; modes below still fall,
/// more slowly (they are what the warm start and the next steps carry). 100 against 30 and 300
/// at a tolerance of 1e-5 (tops of 3.2 to 4): dam break l0 0.02 m to 0.6 s, 27 products per
/// step against 50 and 34; the hydrostatic tank (l0 0.025 m), 79 against 121 and 37, its
/// bottom-pressure noise 0.30 % of ρgH against 0.35 and 0.36 %. The deep tank would take 300,
/// the dam break, the project's main case, takes 100.
const CHEBYSHEV_EIGENVALUE_RATIO: Real = 100.0;

impl MatrixFree {
    /// The consistent system by projected Chebyshev iteration (see
    /// [`ConsistentIteration::Chebyshev`]) or, with `chebyshev` false, by relaxed Jacobi sweeps,
    /// once set up, until `stop` is met. Returns (products with the matrix, mean density error).
    ///
    /// The three-term recurrence of the Chebyshev iteration for the spectrum [a, b] of
    /// `M⁻¹A` (M the diagonal; Saad, Iterative Methods for Sparse Linear Systems, 2nd ed.,
    /// Algorithm 12.1): with θ = (b + a)/2, δ = (b − a)/2, σ = θ/δ, the first step is
    /// `d = M⁻¹r / θ` and then `d ← ρ_k ρ_{k−1} d + (2ρ_k/δ) M⁻¹r`, ρ_k = 1/(2σ − ρ_{k−1}),
    /// ρ_0 = 1/σ; each step `p ← max(p + d, 0)` and d is the step actually taken.
    #[allow(clippy::too_many_arguments)]
    fn projected_iteration(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        stop: Stop,
        max_iterations: usize,
        rows: &mut Rows<'_, '_>,
        chebyshev: bool,
    ) -> (usize, Real) {
        // Jacobi: ω = 0.5 as in IISPH; 0.6 already diverges on the dam break.
        const RELAXATION: Real = 0.5;
        let b = CHEBYSHEV_MAX_EIGENVALUE;
        let a = b / CHEBYSHEV_EIGENVALUE_RATIO;
        let (theta, delta) = (0.5 * (b + a), 0.5 * (b - a));
        let sigma = theta / delta;
        let mut direction = std::mem::take(&mut self.cg[2]);
        direction.clear();
        direction.resize(pressure.len(), 0.0);
        let mut rho = 1.0 / sigma;
        let (mut keep, mut take) = (0.0, if chebyshev { 1.0 / theta } else { RELAXATION });
        let mut products = 0;
        let mut error = Real::INFINITY;
        while products < max_iterations {
            rows.refresh(pressure);
            let sum = self.projected_step(input, pressure, &mut direction, keep, take, rows);
            products += 1;
            let row_error = &self.row_error;
            let met;
            (met, error) = stop.met(sum, || rows.max(|k| row_error[k]));
            if met {
                break;
            }
            if !chebyshev {
                continue;
            }
            let rho_next = 1.0 / (2.0 * sigma - rho);
            keep = rho_next * rho;
            take = 2.0 * rho_next / delta;
            rho = rho_next;
        }
        self.cg[2] = direction;
        (products, error)
    }

    /// One projected step, `d ← keep d + take M⁻¹ r` and `p ← max(p + d, 0)` with d then the step
    /// taken (keep 0 and take ω: a relaxed Jacobi sweep), from `D W Dᵀ p` by the cached pairs.
    /// Returns the summed |residual| where the fluid is compressed (p > 0 or still compressed;
    /// expanded regions at p = 0 are free surface).
    fn projected_step(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        direction: &mut [Real],
        keep: Real,
        take: Real,
        rows: &mut Rows<'_, '_>,
    ) -> Real {
        let mut displacement = std::mem::take(&mut self.displacement);
        self.displace(input, pressure, &mut displacement);
        let mut row_error = std::mem::take(&mut self.row_error);
        row_error.resize(input.kind.len(), 0.0);
        let n_blocks = pressure.len().div_ceil(ROWS_PER_BLOCK);
        pressure
            .par_chunks_mut(ROWS_PER_BLOCK)
            .zip(row_error.par_chunks_mut(ROWS_PER_BLOCK))
            .zip(direction.par_chunks_mut(ROWS_PER_BLOCK))
            .zip(self.blocks[..n_blocks].par_iter())
            .enumerate()
            .with_min_len(MIN_BLOCKS)
            .for_each(|(b, (((p_block, error_block), d_block), block))| {
                let rows = p_block.iter_mut().zip(error_block.iter_mut()).zip(d_block.iter_mut());
                for (r, ((p, error), d)) in rows.enumerate() {
                    let k = b * ROWS_PER_BLOCK + r;
                    *error = 0.0;
                    if !self.active[k] {
                        *d = 0.0;
                        continue;
                    }
                    let (movable, g_sum) = block.movable_row(r);
                    let residual = self.rhs[k] - pair_divergence(movable, g_sum, displacement[k], &displacement);
                    if *p > 0.0 || residual > 0.0 {
                        *error = residual.abs();
                    }
                    let next = (*p + (keep * *d + take * residual / self.diag[k])).max(0.0);
                    *d = next - *p;
                    *p = next;
                }
            });
        let [total] = rows.sums(&mut self.partial, |k| [row_error[k]]);
        self.displacement = displacement;
        self.row_error = row_error;
        total
    }
}

impl SemiImplicit {
    /// Caches the pairs, sets the right-hand side and warm-starts `pressure` for either
    /// iteration on the consistent system; returns the factor `κ Δt² / n0` and the number of
    /// active rows, which turn a summed residual into a mean density error.
    fn set_up_consistent(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        rows: &mut Rows<'_, '_>,
    ) -> (Real, Real) {
        let s = &input.stencil;
        let kappa = DIM_REAL / s.reference.s0;
        let n0 = s.reference.n0;
        let dt = input.dt;
        let n = input.kind.len();
        let mf = &mut self.matrix_free;
        // The pairs may have been cached with n* (`number_density_with_geometry`).
        let positions = input.stencil.positions;
        if std::mem::take(&mut mf.ahead) != Some((positions.as_ptr() as usize, positions.len()))
            || mf.prepared_rows != n
        {
            mf.prepare(&input.geometry(), None);
        }
        mf.mark_active(input);
        let gamma = self.params.source_relaxation;
        // Density invariance asks the correction to bring n* back to n0, from half the last
        // pressure (IISPH's choice): more of it saves Jacobi sweeps on the dam break (0.8: 0.6
        // times as many) but from 0.65 on, the settled hydrostatic column starts to pump: the
        // bottom pressure swings by ±10 % ρgH from step to step. The mixed source asks it to stop
        // the compression rate ṅ* of u* at x*, plus a share of the density error; it does not
        // pump (that share is small), so it starts from the whole last pressure and a settled
        // column needs only the step's change: hydrostatic tank (l0 0.02 m, 2 s), conjugate
        // gradient at 1e-4, 6.4 products per step against 16.4 from half of it.
        let (with_rate, density_weight, warm_start) = match self.params.source {
            Source::DensityInvariance => (false, gamma, 0.5),
            Source::Mixed { density_weight } => (true, gamma * density_weight, 1.0),
        };
        // With an applied gradient g (the incremental splitting), the correction displaces
        // fluid by −Δt² (∇p − g)/ρ, not −Δt² ∇p/ρ = −Δt² κ W Dᵀp: the source gains `D (W g) / κ`,
        // W g the displacement per Δt² that the correction takes back.
        let mut applied = std::mem::take(&mut mf.displacement);
        if let Some(gradient) = input.applied_gradient {
            applied.resize(n, Vec2::zeros());
            applied.par_iter_mut().enumerate().with_min_len(MIN_ENTRIES).for_each(|(i, out)| {
                *out = if input.kind[i] == Kind::Fluid { gradient[i] / input.rest_density[i] } else { Vec2::zeros() };
            });
        }
        let mut rhs = std::mem::take(&mut mf.rhs);
        rhs.resize(n, 0.0);
        let (blocks, active) = (&*mf, &mf.active);
        let applied_ref = input.applied_gradient.map(|_| applied.as_slice());
        rhs.par_iter_mut().enumerate().with_min_len(ROWS_PER_BLOCK).for_each(|(i, out)| {
            *out = if active[i] {
                let rate = if with_rate { dt * blocks.rate_at(i, input.velocity) } else { 0.0 };
                let taken_back = applied_ref.map_or(0.0, |d| blocks.divergence_at(i, d) / kappa);
                (rate + density_weight * (input.number_density[i] - n0)) / (kappa * dt * dt) + taken_back
            } else {
                0.0
            };
        });
        mf.rhs = rhs;
        mf.displacement = applied;
        // Warm start; inactive particles at 0 (or their prescribed pressure).
        for (i, (p, &active)) in pressure.iter_mut().zip(&mf.active).enumerate() {
            *p = if active { warm_start * p.max(0.0) } else { input.prescribed_at(i).unwrap_or(0.0) };
        }
        let active = &mf.active;
        let [n_active] = rows.sums(&mut mf.partial, |k| [Real::from(u8::from(active[k]))]);
        (kappa * dt * dt / n0, n_active.max(1.0))
    }

    /// The consistent system with p ≥ 0 by `iteration`; returns (products with the matrix —
    /// sweeps or conjugate-gradient iterations —, mean density error). On a split run every
    /// product first refreshes the halo of the vector it reads, and the pressure's halo is
    /// refreshed at the end.
    fn solve_consistent(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        (density_tolerance, max_density_error): (Real, Real),
        max_iterations: usize,
        iteration: ConsistentIteration,
        spread: Option<&mut dyn Spread>,
    ) -> (usize, Real) {
        let mut rows = Rows::new(input.order, spread);
        let (to_density, n_active) = self.set_up_consistent(input, pressure, &mut rows);
        let stop = Stop {
            mean: density_tolerance,
            max: max_density_error,
            to_mean: to_density / n_active,
            to_row: to_density,
        };
        let mf = &mut self.matrix_free;
        let (products, error) = match iteration {
            ConsistentIteration::ConjugateGradient => {
                mf.conjugate_gradient(input, pressure, stop, max_iterations, &mut rows)
            }
            ConsistentIteration::Proportioning => mf.proportioning(input, pressure, stop, max_iterations, &mut rows),
            ConsistentIteration::Chebyshev | ConsistentIteration::Jacobi => mf.projected_iteration(
                input,
                pressure,
                stop,
                max_iterations,
                &mut rows,
                iteration == ConsistentIteration::Chebyshev,
            ),
        };
        rows.refresh(pressure);
        (products, error)
    }
}

impl MatrixFree {
    /// The consistent system by conjugate gradient on its active set (see
    /// [`ConsistentIteration::ConjugateGradient`]), once set up, until `stop` is met. Returns
    /// (products with the matrix, mean density error). Hand-written rather than faer's: the
    /// iteration runs on a set of rows that changes between restarts, and stops on the density
    /// error of the complementarity problem (residuals where the fluid carries pressure or is
    /// still compressed), not on a residual norm.
    fn conjugate_gradient(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        stop: Stop,
        max_iterations: usize,
        rows: &mut Rows<'_, '_>,
    ) -> (usize, Real) {
        let n = input.kind.len();
        let mut products = 0;
        let mut error = Real::INFINITY;
        let [mut r, mut z, mut d, mut q] = std::mem::take(&mut self.cg);
        let mut in_set = std::mem::take(&mut self.in_set);
        let mut partial = std::mem::take(&mut self.partial);
        for v in [&mut r, &mut z, &mut d, &mut q] {
            v.resize(n, 0.0);
        }
        in_set.resize(n, false);
        let b = MIN_ENTRIES;
        // (summed |r|, r·z) over the set.
        let measure = |rows: &mut Rows<'_, '_>, partial: &mut Vec<Real>, r: &[Real], z: &[Real], in_set: &[bool]| {
            rows.sums(partial, |k| if in_set[k] { [r[k].abs(), r[k] * z[k]] } else { [0.0; 2] })
        };
        // The largest |r| over the set.
        let largest = |rows: &mut Rows<'_, '_>, r: &[Real], in_set: &[bool]| {
            rows.max(|k| if in_set[k] { r[k].abs() } else { 0.0 })
        };
        while products < max_iterations {
            // The residual at the current pressure; the set is where the fluid carries pressure
            // or is still compressed. z = M⁻¹ r and d = z start the gradient from here.
            let active = std::mem::take(&mut self.active);
            rows.refresh(pressure);
            self.product(input, pressure, &active, &mut q);
            products += 1;
            let (rhs, diag, p) = (&self.rhs, &self.diag, &*pressure);
            (r.par_iter_mut(), z.par_iter_mut(), d.par_iter_mut(), in_set.par_iter_mut())
                .into_par_iter()
                .enumerate()
                .with_min_len(b)
                .for_each(|(k, (r, z, d, set))| {
                    *r = if active[k] { rhs[k] - q[k] } else { 0.0 };
                    *set = active[k] && (p[k] > 0.0 || *r > 0.0);
                    *z = if *set { *r / diag[k] } else { 0.0 };
                    *d = *z;
                });
            self.active = active;
            let [sum, mut rz] = measure(rows, &mut partial, &r, &z, &in_set);
            let met;
            (met, error) = stop.met(sum, || largest(rows, &r, &in_set));
            if met {
                break;
            }
            // Preconditioned conjugate gradient on the set, from the current pressure.
            while products < max_iterations {
                rows.refresh(&mut d);
                self.product(input, &d, &in_set, &mut q);
                products += 1;
                let [dq] = rows.sums(&mut partial, |k| [d[k] * q[k]]);
                // A direction without curvature (round-off at convergence): restart from here.
                if dq.is_nan() || dq <= 0.0 {
                    break;
                }
                let alpha = rz / dq;
                let diag = &self.diag;
                (pressure.par_iter_mut(), r.par_iter_mut(), z.par_iter_mut())
                    .into_par_iter()
                    .enumerate()
                    .with_min_len(b)
                    .for_each(|(k, (p, r, z))| {
                        if in_set[k] {
                            *p += alpha * d[k];
                            *r -= alpha * q[k];
                            *z = *r / diag[k];
                        }
                    });
                let [sum, rz_next] = measure(rows, &mut partial, &r, &z, &in_set);
                let met;
                (met, error) = stop.met(sum, || largest(rows, &r, &in_set));
                if met {
                    break;
                }
                let beta = rz_next / rz;
                rz = rz_next;
                d.par_iter_mut().zip(z.par_iter()).with_min_len(b).for_each(|(d, z)| *d = z + beta * *d);
            }
            // Tension is not carried: clamp, then the next residual updates the set.
            pressure.par_iter_mut().with_min_len(b).for_each(|p| *p = p.max(0.0));
        }
        self.cg = [r, z, d, q];
        self.in_set = in_set;
        self.partial = partial;
        (products, error)
    }
}

impl MatrixFree {
    /// `out = S⁻¹ A S⁻¹ v` on the active rows (S = √diag), `scratch` holding `S⁻¹ v` (its halo
    /// refreshed on a split run).
    fn scaled_product(
        &mut self,
        input: &PressureInput<'_>,
        v: &[Real],
        scratch: &mut [Real],
        out: &mut [Real],
        rows: &mut Rows<'_, '_>,
    ) {
        let scale = std::mem::take(&mut self.scale);
        scratch
            .par_iter_mut()
            .zip(v.par_iter())
            .zip(scale.par_iter())
            .with_min_len(MIN_ENTRIES)
            .for_each(|((t, v), s)| *t = if *s > 0.0 { v / s } else { 0.0 });
        rows.refresh(scratch);
        let active = std::mem::take(&mut self.active);
        self.product(input, scratch, &active, out);
        out.par_iter_mut().zip(scale.par_iter()).with_min_len(MIN_ENTRIES).for_each(|(o, s)| {
            if *s > 0.0 {
                *o /= s;
            }
        });
        self.active = active;
        self.scale = scale;
    }

    /// The gradient `g = S⁻¹ (A x − b)` on the active rows at the pressure `x` (prescribed
    /// values included, its halo refreshed on a split run), in `g`; `q` is scratch.
    fn scaled_gradient(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        g: &mut [Real],
        q: &mut [Real],
        rows: &mut Rows<'_, '_>,
    ) {
        rows.refresh(pressure);
        let active = std::mem::take(&mut self.active);
        self.product(input, pressure, &active, q);
        let (rhs, scale) = (&self.rhs, &self.scale);
        g.par_iter_mut().enumerate().with_min_len(MIN_ENTRIES).for_each(|(k, g)| {
            *g = if active[k] { (q[k] - rhs[k]) / scale[k] } else { 0.0 };
        });
        self.active = active;
    }

    /// The consistent system by MPRGP (see [`ConsistentIteration::Proportioning`]), once set up,
    /// until `stop` is met (on the unscaled residual). Returns (products with the matrix, mean
    /// density error).
    ///
    /// In the scaled unknowns y = S p the problem is: minimise ½ yᵀÃy − b̃ᵀy with y ≥ 0,
    /// Ã = S⁻¹AS⁻¹. The free gradient φ is g where y > 0; the chopped gradient β is min(g, 0)
    /// where y = 0 (rows the residual wants compressed). The density error is the summed
    /// unscaled residual |S(φ + β)|, the measure of the Jacobi sweeps.
    fn proportioning(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        stop: Stop,
        max_iterations: usize,
        rows: &mut Rows<'_, '_>,
    ) -> (usize, Real) {
        // Γ = 1 (Dostál's usual choice); the projected step ᾱ = 0.5 is the relaxation that
        // keeps the Jacobi sweeps stable, so it is below 2 / ‖Ã‖ on our systems.
        const PROPORTION: Real = 1.0;
        const PROJECTED_STEP: Real = 0.5;
        let n = input.kind.len();
        let b = MIN_ENTRIES;
        let [mut g, mut scratch, mut direction, mut q] = std::mem::take(&mut self.cg);
        let mut partial = std::mem::take(&mut self.partial);
        for v in [&mut g, &mut scratch, &mut direction, &mut q] {
            v.resize(n, 0.0);
        }
        let mut scale = std::mem::take(&mut self.scale);
        scale.clear();
        scale.extend(self.diag.iter().zip(&self.active).map(|(&d, &a)| if a { d.sqrt() } else { 0.0 }));
        self.scale = scale;

        // (summed unscaled residual, |β|², |φ|²) at x in one pass: the residual where the
        // fluid carries pressure or is still compressed, the chopped gradient β (rows at p = 0
        // the residual wants compressed) and the free gradient φ.
        let measure = |g: &[Real], x: &[Real], scale: &[Real], rows: &mut Rows<'_, '_>, partial: &mut Vec<Real>| {
            let [error, beta2, phi2] = rows.sums(partial, |k| {
                if scale[k] > 0.0 && (x[k] > 0.0 || g[k] < 0.0) {
                    let g2 = g[k] * g[k];
                    if x[k] > 0.0 { [scale[k] * g[k].abs(), 0.0, g2] } else { [scale[k] * g[k].abs(), g2, 0.0] }
                } else {
                    [0.0; 3]
                }
            });
            (error, beta2, phi2)
        };
        let free =
            |g: &[Real], x: &[Real], scale: &[Real], k: usize| if scale[k] > 0.0 && x[k] > 0.0 { g[k] } else { 0.0 };

        self.scaled_gradient(input, pressure, &mut g, &mut q, rows);
        let mut products = 1;
        let (mut sum, mut beta2, mut phi2) = measure(&g, pressure, &self.scale, rows, &mut partial);
        // The direction starts as the free gradient.
        let fill_free = |direction: &mut [Real], g: &[Real], x: &[Real], scale: &[Real]| {
            direction.par_iter_mut().enumerate().with_min_len(b).for_each(|(k, d)| *d = free(g, x, scale, k));
        };
        fill_free(&mut direction, &g, pressure, &self.scale);
        let error = loop {
            let (met, error) = stop.met(sum, || {
                let scale = &self.scale;
                let x = &*pressure;
                rows.max(|k| if scale[k] > 0.0 && (x[k] > 0.0 || g[k] < 0.0) { scale[k] * g[k].abs() } else { 0.0 })
            });
            if met || products >= max_iterations {
                break error;
            }
            if beta2 <= PROPORTION * PROPORTION * phi2 {
                // A conjugate gradient step on the free rows, as long as it stays feasible.
                self.scaled_product(input, &direction, &mut scratch, &mut q, rows);
                products += 1;
                let [curvature, along] = rows.sums(&mut partial, |k| [direction[k] * q[k], g[k] * direction[k]]);
                if curvature.is_nan() || curvature <= 0.0 {
                    // No curvature left (round-off at convergence): stop where we are.
                    break error;
                }
                let step = along / curvature;
                let scale = &self.scale;
                // The largest feasible step: y − α d ≥ 0 where d > 0.
                let x = &*pressure;
                let feasible = rows.min(|k| {
                    let (s, d) = (scale[k], direction[k]);
                    if s > 0.0 && d > 0.0 { s * x[k] / d } else { Real::INFINITY }
                });
                if step <= feasible {
                    step_along(pressure, &direction, scale, &mut g, &q, step);
                    (sum, beta2, phi2) = measure(&g, pressure, scale, rows, &mut partial);
                    let x = &*pressure;
                    let [gamma] = rows.sums(&mut partial, |k| [free(&g, x, scale, k) * q[k]]);
                    let gamma = gamma / curvature;
                    direction
                        .par_iter_mut()
                        .enumerate()
                        .with_min_len(b)
                        .for_each(|(k, d)| *d = free(&g, x, scale, k) - gamma * *d);
                } else {
                    // Expansion: to the bound, then one projected gradient step, and restart
                    // the conjugate directions from the new free set.
                    g.par_iter_mut().zip(q.par_iter()).with_min_len(b).for_each(|(g, &q)| *g -= feasible * q);
                    let gr = &g;
                    pressure.par_iter_mut().enumerate().with_min_len(b).for_each(|(k, x)| {
                        let s = scale[k];
                        if s > 0.0 {
                            let y = (s * *x - feasible * direction[k]).max(0.0);
                            let phi = if y > 0.0 { gr[k] } else { 0.0 };
                            *x = (y - PROJECTED_STEP * phi).max(0.0) / s;
                        }
                    });
                    self.scaled_gradient(input, pressure, &mut g, &mut q, rows);
                    products += 1;
                    (sum, beta2, phi2) = measure(&g, pressure, &self.scale, rows, &mut partial);
                    fill_free(&mut direction, &g, pressure, &self.scale);
                }
            } else {
                // Proportioning: release the chopped rows along β (they only gain pressure).
                let x = &*pressure;
                let scale = &self.scale;
                direction.par_iter_mut().enumerate().with_min_len(b).for_each(|(k, d)| {
                    *d = if scale[k] > 0.0 && x[k] <= 0.0 && g[k] < 0.0 { g[k] } else { 0.0 };
                });
                self.scaled_product(input, &direction, &mut scratch, &mut q, rows);
                products += 1;
                let [curvature] = rows.sums(&mut partial, |k| [direction[k] * q[k]]);
                if curvature.is_nan() || curvature <= 0.0 {
                    break error;
                }
                let step = beta2 / curvature;
                let scale = &self.scale;
                step_along(pressure, &direction, scale, &mut g, &q, step);
                (sum, beta2, phi2) = measure(&g, pressure, scale, rows, &mut partial);
                fill_free(&mut direction, &g, pressure, scale);
            }
        };
        self.cg = [g, scratch, direction, q];
        self.partial = partial;
        (products, error)
    }
}

/// `y −= step · direction` in the scaled unknowns y = S p (kept ≥ 0 against round-off) and the
/// gradient's matching change `g −= step · q`, q being Ã applied to the direction.
fn step_along(pressure: &mut [Real], direction: &[Real], scale: &[Real], g: &mut [Real], q: &[Real], step: Real) {
    pressure.par_iter_mut().zip(direction.par_iter()).zip(scale.par_iter()).with_min_len(MIN_ENTRIES).for_each(
        |((x, &d), &s)| {
            if s > 0.0 {
                *x = (*x - step * d / s).max(0.0);
            }
        },
    );
    g.par_iter_mut().zip(q.par_iter()).with_min_len(MIN_ENTRIES).for_each(|(g, &q)| *g -= step * q);
}

impl SemiImplicit {
    /// `why` unless the system is the consistent one: what the λ-Laplacian system, assembled
    /// whole, cannot take.
    fn unless_consistent(&self, why: &'static str) -> Option<&'static str> {
        match self.params.system {
            System::Consistent { .. } => None,
            System::Laplacian => Some(why),
        }
    }
}

impl PressureSolver for SemiImplicit {
    /// A split run (`spread`) takes only the consistent system (see
    /// [`PressureSolver::unsplittable`]).
    fn solve(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        spread: Option<&mut dyn Spread>,
    ) -> Result<PressureReport, PressureError> {
        if self.matrix_free.ahead.is_none() {
            self.matrix_free.prepared_rows = 0;
        }
        if let System::Consistent { density_tolerance, max_density_error, max_iterations, iteration } =
            self.params.system
        {
            let (iterations, error) = self.solve_consistent(
                input,
                pressure,
                (density_tolerance, max_density_error),
                max_iterations,
                iteration,
                spread,
            );
            if !error.is_finite() || pressure.iter().any(|p| !p.is_finite()) {
                self.matrix_free.prepared_rows = 0;
                return Err(PressureError::NotConverged(format!("consistent system: density error {error:.3e}")));
            }
            // No Dirichlet set here: the free surface is where the clamp left fluid at p = 0.
            let n_free_surface =
                input.kind.iter().zip(pressure.iter()).filter(|(k, p)| **k == Kind::Fluid && **p == 0.0).count();
            return Ok(PressureReport { iterations, relative_residual: error, n_free_surface });
        }
        self.matrix_free.ahead = None;
        assert!(spread.is_none(), "the λ-Laplacian system is solved on one process only (`unsplittable`)");
        let n_free_surface = self.assembly.detect_free_surface(input, &self.params);
        self.assembly.assemble(input, &self.params, &mut self.divergence);
        let m = self.assembly.particle_of.len();
        if m == 0 {
            pressure.iter_mut().enumerate().for_each(|(i, p)| *p = input.prescribed_at(i).unwrap_or(0.0));
            return Ok(PressureReport { iterations: 0, relative_residual: 0.0, n_free_surface });
        }
        let a = SparseColMat::<usize, Real>::try_new_from_triplets(m, m, &self.assembly.triplets)
            .map_err(|e| PressureError::Assembly(format!("{e:?}")))?;
        let b = Col::<Real>::from_fn(m, |k| self.assembly.rhs[k]);
        let (x, iterations) = match self.params.solver {
            LinearSolver::Cholesky => match a.sp_cholesky(Side::Lower) {
                Ok(llt) => (llt.solve(&b), 0),
                Err(_) => {
                    let lu = a.sp_lu().map_err(|e| PressureError::Singular(format!("{e:?}")))?;
                    (lu.solve(&b), 0)
                }
            },
            LinearSolver::Lu => {
                let lu = a.sp_lu().map_err(|e| PressureError::Singular(format!("{e:?}")))?;
                (lu.solve(&b), 0)
            }
            LinearSolver::ConjugateGradient { rel_tolerance, max_iterations } => {
                self.diagonal_inverse.clear();
                self.diagonal_inverse.resize(m, 0.0);
                for t in &self.assembly.triplets {
                    if t.row == t.col {
                        self.diagonal_inverse[t.row] = 1.0 / t.val;
                    }
                }
                let dinv = Col::<Real>::from_fn(m, |k| self.diagonal_inverse[k]);
                // Warm start from the previous pressure.
                let mut x = Col::<Real>::from_fn(m, |k| pressure[self.assembly.particle_of[k] as usize]);
                let precond = dinv.as_diagonal();
                let params = CgParams { rel_tolerance, max_iters: max_iterations, ..Default::default() };
                let par = Par::Seq;
                let mut mem = MemBuffer::new(conjugate_gradient_scratch::<Real>(precond, a.as_ref(), 1, par));
                let info = conjugate_gradient(
                    x.as_mat_mut(),
                    precond,
                    a.as_ref(),
                    b.as_mat(),
                    params,
                    |_| {},
                    par,
                    MemStack::new(&mut mem),
                )
                .map_err(|e| PressureError::NotConverged(format!("{e:?}")))?;
                (x, info.iter_count)
            }
        };
        let relative_residual = relative_residual(&a, &x, &b);
        if !relative_residual.is_finite() || relative_residual > 1e-6 {
            return Err(PressureError::NotConverged(format!(
                "relative residual {relative_residual:.3e} after {iterations} iterations"
            )));
        }
        pressure.iter_mut().enumerate().for_each(|(i, p)| *p = input.prescribed_at(i).unwrap_or(0.0));
        for (k, &i) in self.assembly.particle_of.iter().enumerate() {
            let value = x[k];
            pressure[i as usize] = if self.params.clamp_negative { value.max(0.0) } else { value };
        }
        Ok(PressureReport { iterations, relative_residual, n_free_surface })
    }

    fn policy(&self) -> Policy {
        self.params.policy()
    }

    /// The consistent system's pair cache holds `g_ij = −w'(r)/r x_ij` at the solve's positions
    /// over the neighbours that carry pressure (fluid and wall; dummies apart), in single
    /// precision: the gradient is then one streaming pass over it instead of a pass over the
    /// neighbour list (measured: 5 % off the dam-break step at 23k particles). The λ-Laplacian system
    /// keeps none.
    fn gradient_at_solve(&self, fluid: &[bool], pressure: &[Real], out: &mut [Vec2]) -> bool {
        matches!(self.params.system, System::Consistent { .. })
            && self.matrix_free.conservative_gradient(fluid, pressure, out)
    }

    /// The consistent system caches its pairs with n* (what its set-up would do anyway, at the
    /// cost of one more weight per pair); the λ-Laplacian system keeps none.
    fn number_density_with_geometry(&mut self, geometry: &PredictedGeometry<'_>, out: &mut [Real]) -> bool {
        if !matches!(self.params.system, System::Consistent { .. }) {
            return false;
        }
        self.matrix_free.prepare(geometry, Some(out));
        let positions = geometry.stencil.positions;
        self.matrix_free.ahead = Some((positions.as_ptr() as usize, positions.len()));
        true
    }

    /// The consistent system takes the applied gradient in its source; the λ-Laplacian one is
    /// refused.
    fn incremental_unsupported(&self) -> Option<&'static str> {
        self.unless_consistent(
            "the λ-Laplacian system has no incremental form here: use the `Consistent` system or the `Relaxed` splitting",
        )
    }

    /// The consistent solve reads, for a row, its neighbours' displacements, each from that
    /// neighbour's pairs: positions two columns out, one more than the chain counts for the
    /// pressure. Its vectors' halos are refreshed before each product and the pressure's after
    /// the solve, so the sweeps do not eat into the halo one by one. The second column is a
    /// margin: a halo too shallow shows as differing bits, not as a failure.
    fn extra_halo_columns(&self) -> usize {
        2
    }

    fn unsplittable(&self) -> Option<&'static str> {
        self.unless_consistent(
            "the λ-Laplacian pressure system (assembled and factorised whole; the default consistent system is split)",
        )
    }

    fn heap_bytes(&self) -> usize {
        let real = std::mem::size_of::<Real>();
        let a = &self.assembly;
        let assembly = (a.unknown_of.capacity() + a.particle_of.capacity()) * std::mem::size_of::<u32>()
            + a.triplets.capacity() * std::mem::size_of::<Triplet<usize, usize, Real>>()
            + a.rhs.capacity() * real
            + a.free_surface.capacity();
        assembly
            + (self.divergence.capacity() + self.diagonal_inverse.capacity()) * real
            + self.matrix_free.heap_bytes()
    }
}

impl MatrixFree {
    /// Approximate heap bytes of the pair cache and the iterations' vectors.
    fn heap_bytes(&self) -> usize {
        let real = std::mem::size_of::<Real>();
        let pairs: usize = self
            .blocks
            .iter()
            .map(|b| {
                (b.start.capacity() + b.movable.capacity()) * std::mem::size_of::<u32>()
                    + b.g_sum.capacity() * std::mem::size_of::<[f32; 2]>()
                    + (b.pairs.capacity() + b.dummies.capacity()) * std::mem::size_of::<Pair>()
            })
            .sum();
        pairs
            + self.active.capacity()
            + self.in_set.capacity()
            + (self.diag.capacity()
                + self.rhs.capacity()
                + self.row_error.capacity()
                + self.partial.capacity()
                + self.scale.capacity())
                * real
            + self.displacement.capacity() * std::mem::size_of::<Vec2>()
            + self.cg.iter().map(|v| v.capacity() * real).sum::<usize>()
    }
}
