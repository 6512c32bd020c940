//! Weakly compressible pressure: Tait's equation of state.

use crate::{
    BufferPressure, CflSignal, DensityEvolution, Method, Policy, PressureError, PressureGradient, PressureInput,
    PressureReport, PressureSolver,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use silt_math::Real;
use silt_particles::Kind;

/// Tait's exponent γ (the paper's eq. 8 and METHOD.md §5).
pub const TAIT_EXPONENT: i32 = 7;

/// Mach number used when c0 is derived from the expected maximum speed: c0 = |u|max / 0.1, so
/// density varies by about 1 % (METHOD.md §5, c0 ≳ 10 |u|max).
pub const DERIVED_MACH: Real = 0.1;

/// How the numerical sound speed c0 is set.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum SoundSpeed {
    /// c0 [m/s] given directly.
    Given(Real),
    /// c0 = |u|max / 0.1 from the expected maximum flow speed [m/s].
    FromMaxSpeed(Real),
}

impl SoundSpeed {
    /// c0 [m/s].
    pub fn value(&self) -> Real {
        match *self {
            SoundSpeed::Given(c0) => c0,
            SoundSpeed::FromMaxSpeed(u_max) => u_max / DERIVED_MACH,
        }
    }
}

/// Parameters of the weakly compressible method.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WcParams {
    /// Numerical sound speed.
    pub sound_speed: SoundSpeed,
    /// Clamp negative pressure to zero (default true): a particle with n* < n0, at the free
    /// surface or in a splash, then carries no tension, which is the free-surface condition.
    #[serde(default = "default_true")]
    pub clamp_negative: bool,
    /// How wall particles get their pressure (default [`WallPressure::NumberDensity`]).
    #[serde(default)]
    pub wall_pressure: WallPressure,
    /// Where the fluid's number density comes from (default from the positions; see
    /// [`DensityEvolution::Continuity`] for the δ-MPS term).
    #[serde(default)]
    pub density: DensityEvolution,
    /// Weight the pairs of the conservative gradient and of the viscous term by their
    /// compression (default true; see [`crate::Policy::compression_weight`]). MPS divides by
    /// the rest number density n0 and takes the rest density for the acceleration, so that in
    /// a fluid compressed by n/n0 = 1 + ε its pressure gradient and its Laplacian count ε more
    /// neighbours and push on ε more mass than there is. At rest the pressure then supports the
    /// weight with a gradient low by about 2ε, and the hydrostatic bottom pressure came out
    /// 1.0 % low at c0 = 10 √(gH) (ε ≈ gH/c0² at the bottom), whatever the spacing; weighted,
    /// on the quick validation's tank: 0.04 % (observed order 0.17 → 1.57); two-layer tank
    /// 1.24 % → 0.27 %. In a sheared layer the viscous stress came out about 2ε too strong:
    /// the 24° μ(I) incline ran at 0.81 of Bagnold's surface speed (0.86 weighted; L2 error
    /// 15.1 → 10.1 %, observed order 0.27 → 0.46); weighted, the Newtonian film comes out too
    /// fast by a first-order error of the same sign as the PPE's (0.75 % against 0.46 % at l0
    /// 5 mm, 0.43 % against 0.23 % at 2.5 mm), which the too-strong viscosity used to offset
    /// (its L2 error 0.28 % before, 0.71 % after at 5 mm; order 0.67 → 0.99).
    #[serde(default = "default_true")]
    pub compression_weight: bool,
}

/// How the pressure of wall particles is set under the equation of state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum WallPressure {
    /// From the fluid beside the wall (Adami, Hu & Adams 2012), for wall and dummy particles:
    /// `p_w = (Σ_f p_f w_wf + g · Σ_f ρ_f (x_w − x_f) w_wf) / Σ_f w_wf` over fluid neighbours f,
    /// 0 with none; the gradient then uses the dummies too. The wall presses on the fluid with
    /// the fluid's own pressure plus the hydrostatic step to the wall, and a sensor on it reads
    /// what the fluid presses; walls are taken as unaccelerated (gates that move do so slowly
    /// against c0).
    ///
    /// Not the default. Measured against [`WallPressure::NumberDensity`] on every WC case of
    /// the quick validation (issue 14, session 31; the default's figures in brackets): it meets
    /// three Lobovsky targets the default misses (sensor-1 arrival 2.4 % late [4.7 %], mean
    /// pressure after arrival 9.7 % [12.5 %] and 9.8 % [18.0 %] off at sensors 1 and 2) and the
    /// two-layer tank's order (floor probe 0.00 % off [0.27 %, not falling with l0]); Bingham
    /// order 0.95 [0.72], 26° μ(I) incline held to 10 s 48 % [74 %], granular runouts a = 2 and
    /// 4 within 8.2 / 0.5 % [21 / 17 %]. But the hydrostatic tank's bottom-pressure noise is
    /// 0.83 % of ρgH [0.29 %; target 0.5 %], at mid-depth as at the floor: the tank's acoustic
    /// modes (10–100 Hz, 92 % of the variance) ring about three times as strongly for the same
    /// kinetic energy. Doubling the artificial viscosity quietens them (0.36 %), but that is
    /// dissipation tuned to one case. And the granular a = 2 column's height falls 14 → 20 %
    /// below the law (target 15 %), a = 0.5's runout is 39 % short [22 %], the dam break's
    /// column height 2.3 % off [1.5 %]. (A wall particle's own number density reads low by
    /// about half the fluid's compression, the wall and dummy rows being an uncompressed
    /// lattice: in the hydrostatic tank the wall row reads about 5 % of ρgH low and the
    /// fluid's bottom rows carry a row-alternating pressure of ±4–5 % that the pressure
    /// gradient does not see, which the extrapolated wall removes.)
    ///
    /// With the artificial viscosity doubled as well (0.05 → 0.1 in every WC case that has it;
    /// session 32) the tank's noise is 0.36 % and the two-layer order 3.1, the Lobovsky means
    /// after arrival 7.9 / 0.6 % off, but the arrival 3.8 % late, the dam-break front speed 2.6 %
    /// slow [0.8 %] and the granular a = 2 height still 20 % low: two targets lost for three.
    /// Where the tank's motion starts (frames at 0.1 s, the ramp's start): the wall particle
    /// level with the top fluid row takes a positive pressure (3.9 Pa where that row has 0) by
    /// the hydrostatic step from the rows below, whose pressure is not hydrostatic (the top rows
    /// of an equation of state on a number density read 0, then high); at one spacing that wall
    /// particle pushes the corner's surface particle as hard as the diagonal ones do, about 7 % of
    /// its weight sideways (1 % on the number-density wall). Pressures taken at the mirror point
    /// across the wall instead (a test on the tank) remove that bias but not the noise (1.0 %).
    Extrapolated,
    /// From the wall particle's own number density through the equation of state, as for fluid
    /// (the plain MPS wall; the default): it reads low where the fluid beside it is thin or
    /// moving away.
    #[default]
    NumberDensity,
}

fn default_true() -> bool {
    true
}

impl WcParams {
    /// The weakly compressible method's policy: the CFL condition and artificial viscosity run
    /// on its sound speed, the conservative gradient (the eq. 4 one gains energy with an equation
    /// of state), and buffers take the pressure of the fluid beside them.
    pub fn policy(&self) -> Policy {
        let c0 = self.sound_speed.value();
        Policy {
            method: Method::Wc,
            cfl_signal: CflSignal::Acoustic(c0),
            artificial_viscosity_speed: Some(c0),
            default_gradient: PressureGradient::Conservative,
            buffer_pressure: BufferPressure::FromAdjacentFluid,
            dummies_carry_pressure: self.wall_pressure == WallPressure::Extrapolated,
            density_evolution: self.density,
            compression_weight: self.compression_weight,
        }
    }
}

/// Tait's equation of state `p_i = (ρ̄_i c0²/γ) ((n*_i/n0)^γ − 1)`, γ = 7, for fluid and wall
/// particles; dummy particles get p = 0 (the gradient leaves them out). With
/// [`WallPressure::Extrapolated`] walls and dummies instead take the fluid's pressure, and the
/// policy says that the gradient uses the dummies too.
///
/// `ρ̄_i` is the rest density smoothed over the particle and its fluid and wall neighbours,
/// `ρ̄_i = ½ ρ_i + ½ Σ_j ρ_j w_ij / Σ_j w_ij` (Shakibaeinia & Jin 2012): across an interface
/// between two densities the stiffness then changes over a kernel width instead of jumping, so
/// the same compression gives the same pressure on both sides and the density jump makes no
/// pressure jump. With one density it is that density and the pass is skipped.
///
/// # References
/// Shakibaeinia, A. & Jin, Y.-C. (2010). A weakly compressible MPS method for modeling of
/// open-boundary free-surface flow. Int. J. Numer. Meth. Fluids 63, 1208–1232. doi:10.1002/fld.2132
/// Shakibaeinia, A. & Jin, Y.-C. (2012). MPS mesh-free particle method for multiphase flows.
/// Comput. Methods Appl. Mech. Engrg. 229–232, 13–26. doi:10.1016/j.cma.2012.03.023
#[derive(Clone, Debug)]
pub struct WeaklyCompressible {
    params: WcParams,
    sound_speed: Real,
    smoothed_density: Vec<Real>,
    /// The extrapolated wall pressures, before they are written.
    wall_pressure: Vec<Real>,
}

impl WeaklyCompressible {
    /// The solver for these parameters.
    pub fn new(params: WcParams) -> Self {
        Self {
            params,
            sound_speed: params.sound_speed.value(),
            smoothed_density: Vec::new(),
            wall_pressure: Vec::new(),
        }
    }

    /// `ρ̄` of every particle into `self.smoothed_density`; false (nothing computed) when the
    /// scene's phases share one rest density (`PressureInput::uniform_density`). A fluid
    /// particle's is the mean of its own and its fluid neighbours' kernel-weighted mean; a wall
    /// particle's is its fluid neighbours' mean, so that it holds the fluid beside it back with
    /// that fluid's stiffness (its nominal density, the scene's first phase, is no material's;
    /// blended in, a floor under a 1950 kg/m³ sediment read 36 % soft, and the two-layer tank's
    /// floor probe 0.27 % low at every spacing, 0.09 % now). The decision is
    /// the scene's, not the particles': a store that holds one phase only (a slab of a split
    /// run) smooths as the whole domain does.
    fn smooth_density(&mut self, input: &PressureInput<'_>) -> bool {
        // Without the modules there is one density (the coupling refuses others).
        if !cfg!(feature = "modules") || input.uniform_density.is_some() {
            return false;
        }
        let s = &input.stencil;
        let kind = input.kind;
        self.smoothed_density.resize(kind.len(), 0.0);
        self.smoothed_density.par_iter_mut().enumerate().with_min_len(1024).for_each(|(i, out)| {
            let own = input.rest_density[i];
            if kind[i] == Kind::Dummy {
                *out = own;
                return;
            }
            // Over fluid neighbours only: a wall's nominal density is not a material's.
            let (mut sum, mut weight) = (0.0, 0.0);
            s.for_each_pair(i, |j, _, _, w| {
                if kind[j] == Kind::Fluid {
                    sum += input.rest_density[j] * w;
                    weight += w;
                }
            });
            *out = match (kind[i], weight > 0.0) {
                (_, false) => own,
                // A wall particle holds back the fluid beside it with that fluid's stiffness.
                (Kind::Wall, true) => sum / weight,
                (_, true) => 0.5 * own + 0.5 * sum / weight,
            };
        });
        true
    }

    /// Pressure [Pa] of a particle of rest density `rho` [kg/m³] at number-density ratio `n*/n0`.
    #[inline]
    pub fn pressure(&self, rho: Real, density_ratio: Real) -> Real {
        let c0 = self.sound_speed;
        let p = rho * c0 * c0 / TAIT_EXPONENT as Real * (density_ratio.powi(TAIT_EXPONENT) - 1.0);
        if self.params.clamp_negative { p.max(0.0) } else { p }
    }
}

/// Wall and dummy pressures from the fluid beside them ([`WallPressure::Extrapolated`]): gathers
/// them into `gathered`, then writes them, so that every boundary particle reads fluid
/// pressures only, whatever the order. A boundary particle with no fluid within r_e gets 0.
fn extrapolate_to_walls(
    input: &PressureInput<'_>,
    density: &[Real],
    clamp: bool,
    gathered: &mut Vec<Real>,
    pressure: &mut [Real],
) {
    let s = &input.stencil;
    let (kind, gravity) = (input.kind, input.gravity);
    let fluid_pressure = &*pressure;
    gathered.resize(kind.len(), 0.0);
    gathered.par_iter_mut().enumerate().with_min_len(1024).for_each(|(i, out)| {
        if kind[i] == Kind::Fluid {
            return;
        }
        let (mut sum_pw, mut sum_head, mut sum_w) = (0.0, 0.0, 0.0);
        s.for_each_pair(i, |j, x_ij, _, w| {
            if kind[j] == Kind::Fluid {
                sum_pw += fluid_pressure[j] * w;
                // x_w − x_f = −x_ij.
                sum_head -= density[j] * gravity.dot(&x_ij) * w;
                sum_w += w;
            }
        });
        let p = if sum_w > 0.0 { (sum_pw + sum_head) / sum_w } else { 0.0 };
        *out = if clamp { p.max(0.0) } else { p };
    });
    pressure.par_iter_mut().zip(gathered.par_iter()).zip(kind.par_iter()).with_min_len(1024).for_each(|((p, w), k)| {
        if *k != Kind::Fluid {
            *p = *w;
        }
    });
}

impl PressureSolver for WeaklyCompressible {
    /// An equation of state: each particle's pressure from its own and its neighbours' values,
    /// the same on a split run (`_spread` is not needed).
    fn solve(
        &mut self,
        input: &PressureInput<'_>,
        pressure: &mut [Real],
        _spread: Option<&mut dyn crate::Spread>,
    ) -> Result<PressureReport, PressureError> {
        let n0 = input.stencil.reference.n0;
        let smoothed = self.smooth_density(input);
        let density = if smoothed { &self.smoothed_density[..] } else { input.rest_density };
        let this = &*self;
        let n_free_surface = pressure
            .par_iter_mut()
            .with_min_len(1024)
            .enumerate()
            .map(|(i, p)| match input.kind[i] {
                Kind::Dummy => {
                    *p = 0.0;
                    0
                }
                Kind::Fluid | Kind::Wall => {
                    *p = this.pressure(density[i], input.number_density[i] / n0);
                    usize::from(*p <= 0.0 && input.kind[i] == Kind::Fluid)
                }
            })
            .sum();
        if self.params.wall_pressure == WallPressure::Extrapolated {
            extrapolate_to_walls(input, density, self.params.clamp_negative, &mut self.wall_pressure, pressure);
        }
        if let Some(fixed) = input.prescribed {
            for (p, &v) in pressure.iter_mut().zip(fixed) {
                if v.is_finite() {
                    *p = v;
                }
            }
        }
        if let Some(index) = pressure.iter().position(|p| !p.is_finite()) {
            return Err(PressureError::NotFinite { index, density_ratio: input.number_density[index] / n0 });
        }
        Ok(PressureReport { iterations: 0, relative_residual: 0.0, n_free_surface })
    }

    fn policy(&self) -> Policy {
        self.params.policy()
    }

    fn unsplittable(&self) -> Option<&'static str> {
        None
    }

    fn heap_bytes(&self) -> usize {
        (self.smoothed_density.capacity() + self.wall_pressure.capacity()) * std::mem::size_of::<Real>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tait_values() {
        let wc = WeaklyCompressible::new(WcParams {
            sound_speed: SoundSpeed::Given(20.0),
            clamp_negative: true,
            wall_pressure: WallPressure::NumberDensity,
            density: Default::default(),
            compression_weight: true,
        });
        assert_eq!(wc.pressure(1000.0, 1.0), 0.0);
        let expected = 1000.0 * 400.0 / 7.0 * (1.01f64.powi(7) - 1.0);
        assert!((wc.pressure(1000.0, 1.01) - expected).abs() < 1e-9 * expected);
        assert_eq!(wc.pressure(1000.0, 0.95), 0.0, "clamped");
        let unclamped = WeaklyCompressible::new(WcParams {
            sound_speed: SoundSpeed::Given(20.0),
            clamp_negative: false,
            wall_pressure: WallPressure::NumberDensity,
            density: Default::default(),
            compression_weight: true,
        });
        assert!(unclamped.pressure(1000.0, 0.95) < 0.0);
        // Small compression: p ≈ ρ c0² (n/n0 − 1).
        let p = wc.pressure(1000.0, 1.0 + 1e-6);
        assert!((p / (1000.0 * 400.0 * 1e-6) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn derived_sound_speed_is_ten_times_max_speed() {
        assert!((SoundSpeed::FromMaxSpeed(6.0).value() - 60.0).abs() < 1e-12);
    }
}
