//! Constitutive laws, evaluated per particle.
//!
//! Owns the [`Rheology`] trait and the laws a scene can choose through [`Material`].
//! A law sees only point values (strain-rate norm, pressure): it knows nothing of particles,
//! neighbours or kernels (see `ARCHITECTURE.md`), so a new law is one type in this crate.

#![warn(missing_docs)]

use serde::{Deserialize, Serialize};
use silt_math::Real;

/// A constitutive law written as an effective dynamic viscosity.
pub trait Rheology: Send + Sync {
    /// Effective dynamic viscosity η [Pa·s] at strain-rate norm `‖E‖` [1/s] and effective
    /// pressure `p` [Pa] (a law clamps `p < 0` to 0 where pressure matters).
    fn effective_viscosity(&self, strain_rate_norm: Real, pressure: Real) -> Real;

    /// Whether η depends on the strain rate, so that the solver must compute `E` every step.
    fn needs_strain_rate(&self) -> bool;

    /// Largest η the law can return [Pa·s]: it sets the viscous time-step limit.
    fn max_viscosity(&self) -> Real;

    /// Whether η depends on the pressure (a frictional law), so that the solver must prepare
    /// the pressure the law sees. Default false.
    fn needs_pressure(&self) -> bool {
        false
    }
}

/// A Newtonian fluid: constant viscosity (water: 1.0e-3 Pa·s at 20 °C).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Newtonian {
    /// Dynamic viscosity μ [Pa·s], ≥ 0.
    pub viscosity: Real,
}

impl Rheology for Newtonian {
    #[inline]
    fn effective_viscosity(&self, _strain_rate_norm: Real, _pressure: Real) -> Real {
        self.viscosity
    }
    fn needs_strain_rate(&self) -> bool {
        false
    }
    fn max_viscosity(&self) -> Real {
        self.viscosity
    }
}

/// `1 − exp(−m‖E‖)` over `2‖E‖` [s], the Papanastasiou factor that turns a stress into a finite
/// viscosity: it tends to `m/2` as `‖E‖ → 0` and to `1/(2‖E‖)` (the unregularised plastic term)
/// once `m‖E‖ ≫ 1`. `‖E‖ = sqrt(½ E:E)`, so in simple shear `2‖E‖ = γ̇`.
#[inline]
fn regularised_inverse_shear_rate(strain_rate_norm: Real, regularisation: Real) -> Real {
    let x = regularisation * strain_rate_norm;
    if x < 1e-8 {
        // Series of (1 − e^{−x})/x = 1 − x/2 + …, exact to rounding here.
        0.5 * regularisation * (1.0 - 0.5 * x)
    } else {
        -(-x).exp_m1() / (2.0 * strain_rate_norm)
    }
}

/// `μ_s + (μ_2 − μ_s)/(X0/X + 1)`: friction rising from μ_s at X = 0 to μ_2 as the shear number X
/// grows, halfway at X0 (the form of both μ(I) and μ(I_v)).
#[inline]
fn saturating_friction(mu_s: Real, mu_2: Real, halfway: Real, number: Real) -> Real {
    if number <= 0.0 {
        return mu_s;
    }
    mu_s + (mu_2 - mu_s) / (halfway / number + 1.0)
}

/// A shear number `f(γ̇, p)` at γ̇ = 2‖E‖ and p ≥ 0 (negative p taken as 0): 0 without shear,
/// infinite with shear and no pressure.
#[inline]
fn shear_number(strain_rate_norm: Real, pressure: Real, f: impl FnOnce(Real, Real) -> Real) -> Real {
    let p = pressure.max(0.0);
    let shear_rate = 2.0 * strain_rate_norm;
    if shear_rate == 0.0 {
        return 0.0;
    }
    if p == 0.0 {
        return Real::INFINITY;
    }
    f(shear_rate, p)
}

/// Bingham plastic with Papanastasiou's regularisation (Papanastasiou 1987):
/// `η = μ_p + τ_y (1 − exp(−m‖E‖)) / (2‖E‖)`, capped at `max_viscosity`. In simple shear the
/// stress is `τ_y + μ_p γ̇` once `m γ̇ ≫ 1`.
///
/// Papanastasiou, T. C. (1987). Flows of materials with yield. J. Rheol. 31(5), 385–404.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bingham {
    /// Yield stress τ_y [Pa], ≥ 0.
    pub yield_stress: Real,
    /// Plastic viscosity μ_p [Pa·s], ≥ 0.
    pub plastic_viscosity: Real,
    /// Regularisation m [s]: larger is closer to the ideal plastic, and stiffer.
    pub regularisation: Real,
    /// Cap η_max [Pa·s]: it sets the viscous time-step limit.
    pub max_viscosity: Real,
}

impl Rheology for Bingham {
    #[inline]
    fn effective_viscosity(&self, strain_rate_norm: Real, _pressure: Real) -> Real {
        let eta = self.plastic_viscosity
            + self.yield_stress * regularised_inverse_shear_rate(strain_rate_norm, self.regularisation);
        eta.min(self.max_viscosity)
    }
    fn needs_strain_rate(&self) -> bool {
        true
    }
    fn max_viscosity(&self) -> Real {
        self.max_viscosity
    }
}

/// Herschel–Bulkley–Papanastasiou: `η = K γ̇^{n−1} + τ_y (1 − exp(−m‖E‖)) / (2‖E‖)` with
/// `γ̇ = 2‖E‖`, capped at `max_viscosity` (which also bounds the power-law part of a
/// shear-thinning law, n < 1, at rest). n = 1 is Bingham with μ_p = K.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HerschelBulkley {
    /// Yield stress τ_y [Pa], ≥ 0.
    pub yield_stress: Real,
    /// Consistency K [Pa·sⁿ], ≥ 0.
    pub consistency: Real,
    /// Flow index n > 0 (n < 1 shear-thinning, n > 1 shear-thickening).
    pub flow_index: Real,
    /// Regularisation m [s].
    pub regularisation: Real,
    /// Cap η_max [Pa·s].
    pub max_viscosity: Real,
}

impl Rheology for HerschelBulkley {
    #[inline]
    fn effective_viscosity(&self, strain_rate_norm: Real, _pressure: Real) -> Real {
        let shear_rate = 2.0 * strain_rate_norm;
        let power = if shear_rate > 0.0 {
            self.consistency * shear_rate.powf(self.flow_index - 1.0)
        } else if self.flow_index < 1.0 {
            Real::INFINITY
        } else if self.flow_index == 1.0 {
            self.consistency
        } else {
            0.0
        };
        let eta = power + self.yield_stress * regularised_inverse_shear_rate(strain_rate_norm, self.regularisation);
        eta.min(self.max_viscosity)
    }
    fn needs_strain_rate(&self) -> bool {
        true
    }
    fn max_viscosity(&self) -> Real {
        self.max_viscosity
    }
}

/// The μ(I) law of dense granular flow (GdR MiDi 2004; Jop, Forterre & Pouliquen 2006),
/// METHOD.md §3, as an effective viscosity:
/// `η = μ(I) p (1 − exp(−m‖E‖)) / (2‖E‖)`, `μ(I) = μ_s + (μ_2 − μ_s)/(I0/I + 1)`,
/// `I = 2‖E‖ d / sqrt(p/ρ_s)`, capped at `max_viscosity`.
///
/// - I uses `γ̇ = 2‖E‖` (the shear rate of simple shear), the definition under which published
///   (μ_s, μ_2, I0) were fitted: no rescaling of I0 is needed.
/// - `p` is the effective (inter-granular) pressure the caller passes; a negative value is taken
///   as 0, which leaves only the regularised, capped remainder: a sediment in tension has no
///   frictional strength.
/// - Below yield, `|τ| < μ_s p`, the regularised viscosity is large (`μ_s p m / 2` at rest) and
///   capped: the Mohr–Coulomb criterion emerges from the law rather than being imposed.
///
/// GdR MiDi (2004). On dense granular flows. Eur. Phys. J. E 14, 341–365.
/// Jop, P., Forterre, Y. & Pouliquen, O. (2006). A constitutive law for dense granular flows.
/// Nature 441, 727–730.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuI {
    /// Static friction coefficient μ_s = tan φ_s.
    pub mu_s: Real,
    /// Limiting friction coefficient μ_2 = tan φ_2 (> μ_s).
    pub mu_2: Real,
    /// I0, the inertial number at which μ is halfway between μ_s and μ_2.
    pub i0: Real,
    /// Grain diameter d_s [m].
    pub grain_diameter: Real,
    /// Grain (solid) density ρ_s [kg/m³].
    pub grain_density: Real,
    /// Regularisation m [s] (multiplies ‖E‖).
    pub regularisation: Real,
    /// Cap η_max [Pa·s]: it sets the viscous time-step limit.
    pub max_viscosity: Real,
    /// Floor η_min [Pa·s] (default 0). At a free surface the discrete pressure of the top one or
    /// two particle rows is far below the overburden (their kernel is cut), so μ(I) p gives them
    /// no viscosity and, through the harmonic mean of eq. 5, no stress from the rows below: they
    /// slide off freely. A floor of the order of the steady viscosity one spacing below the
    /// surface keeps them attached.
    #[serde(default)]
    pub min_viscosity: Real,
}

impl MuI {
    /// The friction coefficient μ(I).
    #[inline]
    pub fn friction(&self, inertial_number: Real) -> Real {
        saturating_friction(self.mu_s, self.mu_2, self.i0, inertial_number)
    }

    /// The inertial number `I = 2‖E‖ d / sqrt(p/ρ_s)` (infinite at p = 0 with shear).
    #[inline]
    pub fn inertial_number(&self, strain_rate_norm: Real, pressure: Real) -> Real {
        shear_number(strain_rate_norm, pressure, |shear_rate, p| {
            shear_rate * self.grain_diameter / (p / self.grain_density).sqrt()
        })
    }

    /// Glass beads of Jop, Forterre & Pouliquen (2006): μ_s = tan 20.9° = 0.38186,
    /// μ_2 = tan 32.76° = 0.64347, I0 = 0.279 (as quoted by Schneiderbauer et al. 2012; see
    /// `../shared/reference/mu_i_rheology/parameters.csv`). The paper's grain size and density
    /// are not in our sources: the caller gives them, with the regularisation and the cap.
    pub fn glass_beads_jop2006(
        grain_diameter: Real,
        grain_density: Real,
        regularisation: Real,
        max_viscosity: Real,
    ) -> Self {
        MuI {
            mu_s: 0.38186,
            mu_2: 0.64347,
            i0: 0.279,
            grain_diameter,
            grain_density,
            regularisation,
            max_viscosity,
            min_viscosity: 0.0,
        }
    }

    /// The sand of Spinewine & Zech (2007) as tabulated by Ghaitanellis et al. (2018, Table 3):
    /// d = 1.89 mm, ρ_s = 2683 kg/m³, friction angle 30° so μ_s = tan 30° = 0.57735. No μ_2 or
    /// I0 was measured for it: μ_2 − μ_s = 0.26 and I0 = 0.279 are the glass-bead values of
    /// Jop et al. (2006), an assumption to state wherever this set is used.
    pub fn sand_spinewine_zech2007(regularisation: Real, max_viscosity: Real) -> Self {
        let mu_s = 30.0_f64.to_radians().tan();
        MuI {
            mu_s,
            mu_2: mu_s + 0.26,
            i0: 0.279,
            grain_diameter: 1.89e-3,
            grain_density: 2683.0,
            regularisation,
            max_viscosity,
            min_viscosity: 0.0,
        }
    }
}

impl MuI {
    /// The effective viscosity with `extra_friction` added to μ(I) (the dilatancy term tan ψ,
    /// which may be negative; the friction is kept ≥ 0).
    #[inline]
    pub fn effective_viscosity_with(&self, strain_rate_norm: Real, pressure: Real, extra_friction: Real) -> Real {
        let p = pressure.max(0.0);
        let mu = (self.friction(self.inertial_number(strain_rate_norm, p)) + extra_friction).max(0.0);
        let eta = mu * p * regularised_inverse_shear_rate(strain_rate_norm, self.regularisation);
        eta.max(self.min_viscosity).min(self.max_viscosity)
    }
}

impl Rheology for MuI {
    #[inline]
    fn effective_viscosity(&self, strain_rate_norm: Real, pressure: Real) -> Real {
        self.effective_viscosity_with(strain_rate_norm, pressure, 0.0)
    }
    fn needs_strain_rate(&self) -> bool {
        true
    }
    fn max_viscosity(&self) -> Real {
        self.max_viscosity
    }
    fn needs_pressure(&self) -> bool {
        true
    }
}

/// The μ(I_v) law of dense suspensions in the viscous regime (Boyer, Guazzelli & Pouliquen
/// 2011), as an effective viscosity: small grains in a viscous liquid, whose friction follows the
/// viscous number `I_v = η_f γ̇ / p'` (γ̇ = 2‖E‖), not the inertial number.
///
/// `μ(I_v) = μ_s + (μ_2 − μ_s)/(1 + I0/I_v) + I_v + (5/2) φ_m I_v^{1/2}`, so the shear stress
/// `τ = μ(I_v) p'` is the contact friction `μ_c(I_v) p'` plus the hydrodynamic part
/// `η_f γ̇ + (5/2) φ_m sqrt(η_f γ̇ p')`. Written as an effective viscosity with the
/// regularisation of [`MuI`]:
/// `η = η_f + (μ_c p' + (5/2) φ_m sqrt(η_f γ̇ p')) (1 − exp(−m‖E‖))/(2‖E‖)`, capped at
/// `max_viscosity`. At p' = 0 the mixture keeps the liquid's viscosity and no strength.
///
/// The same fit gives the solid fraction of steady shear, `φ_eq(I_v) = φ_m / (1 + I_v^{1/2})`
/// ([`equilibrium_fraction`](Self::equilibrium_fraction)): the state a dilatant or contracting
/// packing relaxes to (the pore-pressure module of the coupling layer).
///
/// Boyer, F., Guazzelli, É. & Pouliquen, O. (2011). Unifying suspension and granular rheology.
/// Phys. Rev. Lett. 107, 188301. (Their beads: μ_s 0.32, μ_2 0.7, I0 0.005, φ_m 0.585.)
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuIv {
    /// Static friction coefficient μ_s (μ_1 of Boyer et al.).
    pub mu_s: Real,
    /// Limiting contact friction μ_2 (> μ_s).
    pub mu_2: Real,
    /// I0, the viscous number at which the contact friction is halfway between μ_s and μ_2.
    pub i0: Real,
    /// Dynamic viscosity of the interstitial liquid η_f [Pa·s].
    pub fluid_viscosity: Real,
    /// Maximum (jamming) solid fraction φ_m, in (0, 1).
    pub max_solid_fraction: Real,
    /// Regularisation m [s] (multiplies ‖E‖).
    pub regularisation: Real,
    /// Cap η_max [Pa·s]: it sets the viscous time-step limit.
    pub max_viscosity: Real,
}

impl MuIv {
    /// The contact friction `μ_c(I_v) = μ_s + (μ_2 − μ_s)/(1 + I0/I_v)` (μ_s at I_v = 0).
    #[inline]
    pub fn contact_friction(&self, viscous_number: Real) -> Real {
        saturating_friction(self.mu_s, self.mu_2, self.i0, viscous_number)
    }

    /// The whole friction coefficient `μ(I_v) = μ_c(I_v) + I_v + (5/2) φ_m I_v^{1/2}`.
    #[inline]
    pub fn friction(&self, viscous_number: Real) -> Real {
        let iv = viscous_number.max(0.0);
        self.contact_friction(iv) + iv + 2.5 * self.max_solid_fraction * iv.sqrt()
    }

    /// The viscous number `I_v = η_f 2‖E‖ / p'` (infinite at p' = 0 with shear, 0 without).
    #[inline]
    pub fn viscous_number(&self, strain_rate_norm: Real, pressure: Real) -> Real {
        shear_number(strain_rate_norm, pressure, |shear_rate, p| self.fluid_viscosity * shear_rate / p)
    }

    /// The solid fraction of steady shear at viscous number I_v: `φ_m / (1 + I_v^{1/2})`.
    #[inline]
    pub fn equilibrium_fraction(&self, viscous_number: Real) -> Real {
        self.max_solid_fraction / (1.0 + viscous_number.max(0.0).sqrt())
    }

    /// The effective viscosity with `extra_friction` added to the contact friction (the
    /// dilatancy term tan ψ of Pailha & Pouliquen 2009, which may be negative; the contact
    /// friction is kept ≥ 0), at strain-rate norm `‖E‖` and effective pressure `p'`.
    #[inline]
    pub fn effective_viscosity_with(&self, strain_rate_norm: Real, pressure: Real, extra_friction: Real) -> Real {
        let p = pressure.max(0.0);
        let iv = self.viscous_number(strain_rate_norm, p);
        let contact = (self.contact_friction(iv) + extra_friction).max(0.0);
        let shear_rate = 2.0 * strain_rate_norm;
        let hydrodynamic = 2.5 * self.max_solid_fraction * (self.fluid_viscosity * shear_rate * p).sqrt();
        let eta = (contact * p + hydrodynamic) * regularised_inverse_shear_rate(strain_rate_norm, self.regularisation)
            + self.fluid_viscosity;
        eta.min(self.max_viscosity)
    }
}

impl Rheology for MuIv {
    #[inline]
    fn effective_viscosity(&self, strain_rate_norm: Real, pressure: Real) -> Real {
        self.effective_viscosity_with(strain_rate_norm, pressure, 0.0)
    }
    fn needs_strain_rate(&self) -> bool {
        true
    }
    fn max_viscosity(&self) -> Real {
        self.max_viscosity
    }
    fn needs_pressure(&self) -> bool {
        true
    }
}

/// The laws a scene can give a fluid, by name.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Material {
    /// Constant viscosity, see [`Newtonian`].
    Newtonian(Newtonian),
    /// Bingham plastic, see [`Bingham`].
    Bingham(Bingham),
    /// Herschel–Bulkley–Papanastasiou, see [`HerschelBulkley`].
    HerschelBulkley(HerschelBulkley),
    /// Dense granular μ(I), see [`MuI`].
    MuI(MuI),
    /// Dense suspension μ(I_v) (viscous regime), see [`MuIv`].
    MuIv(MuIv),
}

impl Material {
    /// The law's name for reports: `Newtonian`, `Bingham`, `Herschel–Bulkley`, `μ(I)` or `μ(I_v)`.
    pub fn name(&self) -> &'static str {
        match self {
            Material::Newtonian(_) => "Newtonian",
            Material::Bingham(_) => "Bingham",
            Material::HerschelBulkley(_) => "Herschel–Bulkley",
            Material::MuI(_) => "μ(I)",
            Material::MuIv(_) => "μ(I_v)",
        }
    }

    /// The dimensionless shear number a frictional law follows at strain-rate norm `‖E‖` and
    /// effective pressure `p`: I_v for μ(I_v), I for μ(I); `None` for a law without friction.
    pub fn shear_number(&self, strain_rate_norm: Real, pressure: Real) -> Option<Real> {
        match self {
            Material::MuI(m) => Some(m.inertial_number(strain_rate_norm, pressure)),
            Material::MuIv(m) => Some(m.viscous_number(strain_rate_norm, pressure)),
            _ => None,
        }
    }

    /// The effective viscosity of a frictional law with `extra_friction` added to its friction
    /// (the dilatancy term tan ψ); the plain effective viscosity for the other laws.
    pub fn effective_viscosity_with(&self, strain_rate_norm: Real, pressure: Real, extra_friction: Real) -> Real {
        match self {
            Material::MuI(m) => m.effective_viscosity_with(strain_rate_norm, pressure, extra_friction),
            Material::MuIv(m) => m.effective_viscosity_with(strain_rate_norm, pressure, extra_friction),
            other => other.effective_viscosity(strain_rate_norm, pressure),
        }
    }

    /// The law as a trait object.
    pub fn law(&self) -> &dyn Rheology {
        match self {
            Material::Newtonian(n) => n,
            Material::Bingham(b) => b,
            Material::HerschelBulkley(h) => h,
            Material::MuI(m) => m,
            Material::MuIv(m) => m,
        }
    }
}

impl Rheology for Material {
    #[inline]
    fn effective_viscosity(&self, strain_rate_norm: Real, pressure: Real) -> Real {
        match self {
            Material::Newtonian(n) => n.effective_viscosity(strain_rate_norm, pressure),
            Material::Bingham(b) => b.effective_viscosity(strain_rate_norm, pressure),
            Material::HerschelBulkley(h) => h.effective_viscosity(strain_rate_norm, pressure),
            Material::MuI(m) => m.effective_viscosity(strain_rate_norm, pressure),
            Material::MuIv(m) => m.effective_viscosity(strain_rate_norm, pressure),
        }
    }
    fn needs_strain_rate(&self) -> bool {
        self.law().needs_strain_rate()
    }
    fn max_viscosity(&self) -> Real {
        self.law().max_viscosity()
    }
    fn needs_pressure(&self) -> bool {
        self.law().needs_pressure()
    }
}

/// Sub-particle-scale turbulence: the Smagorinsky eddy viscosity of METHOD.md §6,
/// `ν_t = (C_s l0)² √2 ‖E‖` with `‖E‖ = sqrt(½ E:E)` (Gotoh, Shibahara & Sakai 2001, the SPS
/// model for MPS). Near a no-slip wall it supplies the wall shear stress of a turbulent flow that
/// the particle resolution cannot resolve.
///
/// Gotoh, H., Shibahara, T. & Sakai, T. (2001). Sub-particle-scale turbulence model for the MPS
/// method. Computational Fluid Dynamics Journal 9(4), 339–347.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Smagorinsky {
    /// C_s (0.12 to 0.15 is usual).
    pub coefficient: Real,
}

impl Smagorinsky {
    /// Eddy viscosity ν_t [m²/s] at strain-rate norm `‖E‖` [1/s] with filter width `l0` [m].
    #[inline]
    pub fn eddy_viscosity(&self, strain_rate_norm: Real, filter_width: Real) -> Real {
        let length = self.coefficient * filter_width;
        length * length * std::f64::consts::SQRT_2 * strain_rate_norm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smagorinsky_in_simple_shear() {
        // u = (γ̇ y, 0): ‖E‖ = γ̇/2, so ν_t = (C_s l0)² γ̇ / √2.
        let model = Smagorinsky { coefficient: 0.12 };
        let (shear_rate, l0) = (40.0, 0.01);
        let expected = (0.12 * l0) * (0.12 * l0) * shear_rate / std::f64::consts::SQRT_2;
        assert!((model.eddy_viscosity(0.5 * shear_rate, l0) - expected).abs() < 1e-15);
        assert_eq!(model.eddy_viscosity(0.0, l0), 0.0);
    }

    fn beads() -> MuI {
        MuI::glass_beads_jop2006(0.5e-3, 2500.0, 1.0e3, 1.0e4)
    }

    #[test]
    fn mu_i_friction_limits() {
        let law = beads();
        assert_eq!(law.friction(0.0), law.mu_s);
        assert!((law.friction(1e-9) - law.mu_s).abs() < 1e-8);
        assert!((law.friction(1e9) - law.mu_2).abs() < 1e-9);
        // At I = I0, μ is halfway.
        assert!((law.friction(law.i0) - 0.5 * (law.mu_s + law.mu_2)).abs() < 1e-12);
    }

    #[test]
    fn mu_i_stress_in_simple_shear() {
        // Well above yield (m γ̇ ≫ 1) and below the cap, the shear stress η γ̇ is μ(I) p with
        // I = γ̇ d / sqrt(p/ρ_s).
        let law = beads();
        let (shear_rate, p) = (20.0, 2000.0);
        let eta = law.effective_viscosity(0.5 * shear_rate, p);
        let i = shear_rate * 0.5e-3 / (p / 2500.0_f64).sqrt();
        let expected = law.friction(i) * p;
        assert!((eta * shear_rate - expected).abs() < 1e-9 * expected, "{} vs {expected}", eta * shear_rate);
    }

    /// Boyer et al.'s (2011) beads in a liquid of 12 mPa·s; m large enough that the
    /// regularisation is 1 to rounding at the shear rates tested.
    fn suspension() -> MuIv {
        MuIv {
            mu_s: 0.32,
            mu_2: 0.7,
            i0: 0.005,
            fluid_viscosity: 0.012,
            max_solid_fraction: 0.585,
            regularisation: 1.0e4,
            max_viscosity: 1.0e6,
        }
    }

    #[test]
    fn mu_iv_stress_in_simple_shear() {
        // At I_v = I0 (γ̇ = I0 p'/η_f) the contact friction is halfway between μ_s and μ_2:
        // τ/p' = 0.51 + I0 + 2.5 φ_m sqrt(I0) = 0.51 + 0.005 + 1.4625 × 0.0707107 = 0.6184144.
        let law = suspension();
        let p = 100.0;
        let shear_rate = law.i0 * p / law.fluid_viscosity;
        assert!((law.viscous_number(0.5 * shear_rate, p) - law.i0).abs() < 1e-15);
        let stress = law.effective_viscosity(0.5 * shear_rate, p) * shear_rate;
        assert!((stress - 61.84144).abs() < 1e-4, "τ = {stress} Pa");
        // Slow shear: τ/p' tends to μ_s (I_v = 1.2e-7 here).
        let slow = 1.0e-3;
        let ratio = law.effective_viscosity(0.5 * slow, p) * slow / p;
        assert!((ratio - law.mu_s).abs() < 0.01 * law.mu_s, "τ/p' = {ratio}");
        // Fast shear (I_v = 12): the liquid's viscous stress dominates, τ ≈ η_f γ̇ (1 + ...).
        let fast = 1.0e5;
        let stress = law.effective_viscosity(0.5 * fast, p) * fast;
        let expected = (law.contact_friction(12.0) + 12.0 + 2.5 * 0.585 * 12.0_f64.sqrt()) * p;
        assert!((stress - expected).abs() < 1e-9 * expected, "{stress} vs {expected}");
    }

    #[test]
    fn mu_iv_without_effective_pressure_is_the_liquid() {
        let law = suspension();
        for e in [0.0, 1e-3, 1.0, 100.0] {
            assert_eq!(law.effective_viscosity(e, 0.0), law.fluid_viscosity);
            assert_eq!(law.effective_viscosity(e, -50.0), law.fluid_viscosity);
        }
        // A deep, still bed is capped.
        assert_eq!(law.effective_viscosity(0.0, 1.0e6), law.max_viscosity);
    }

    #[test]
    fn mu_iv_equilibrium_fraction_and_dilatancy_friction() {
        let law = suspension();
        assert_eq!(law.equilibrium_fraction(0.0), 0.585);
        // I_v = 0.01: φ_m / 1.1.
        assert!((law.equilibrium_fraction(0.01) - 0.531_818_181_8).abs() < 1e-9);
        // An extra friction tan ψ adds tan ψ p' to the stress; a negative one cannot make the
        // contact friction negative.
        let (shear_rate, p) = (10.0, 200.0);
        let base = law.effective_viscosity(0.5 * shear_rate, p) * shear_rate;
        let dilated = law.effective_viscosity_with(0.5 * shear_rate, p, 0.1) * shear_rate;
        assert!((dilated - base - 0.1 * p).abs() < 1e-9 * base, "{dilated} − {base}");
        let floor = law.effective_viscosity_with(0.5 * shear_rate, p, -10.0) * shear_rate;
        let hydrodynamic = 2.5 * 0.585 * (0.012 * shear_rate * p).sqrt() + 0.012 * shear_rate;
        assert!((floor - hydrodynamic).abs() < 1e-9 * hydrodynamic, "{floor} vs {hydrodynamic}");
    }

    #[test]
    fn mu_i_at_rest_is_finite_and_capped() {
        let law = beads();
        // ‖E‖ → 0: η → μ_s p m / 2, finite.
        let p = 10.0;
        let at_rest = law.effective_viscosity(0.0, p);
        assert!((at_rest - law.mu_s * p * law.regularisation / 2.0).abs() < 1e-9 * at_rest);
        assert_eq!(law.effective_viscosity(1e-300, p), at_rest);
        // A deep, still bed would exceed the cap: it holds.
        assert_eq!(law.effective_viscosity(0.0, 1e6), law.max_viscosity);
        assert!(law.effective_viscosity(1e-6, 1e6) <= law.max_viscosity);
    }

    #[test]
    fn mu_i_negative_pressure_is_zero() {
        let law = beads();
        for e in [0.0, 1e-3, 1.0, 100.0] {
            assert_eq!(law.effective_viscosity(e, -500.0), law.effective_viscosity(e, 0.0));
            assert_eq!(law.effective_viscosity(e, 0.0), 0.0, "no strength without pressure");
        }
    }

    #[test]
    fn bingham_and_herschel_bulkley() {
        let (tau_y, mu_p) = (50.0, 0.2);
        let b = Bingham { yield_stress: tau_y, plastic_viscosity: mu_p, regularisation: 1.0e4, max_viscosity: 1.0e6 };
        // Sheared well past yield: stress τ_y + μ_p γ̇.
        let shear_rate = 10.0;
        let stress = b.effective_viscosity(0.5 * shear_rate, 0.0) * shear_rate;
        assert!((stress - (tau_y + mu_p * shear_rate)).abs() < 1e-9 * stress);
        // At rest: μ_p + τ_y m / 2, finite.
        assert!((b.effective_viscosity(0.0, 0.0) - (mu_p + tau_y * 1.0e4 / 2.0)).abs() < 1e-6);
        // n = 1 Herschel–Bulkley is Bingham.
        let hb = HerschelBulkley {
            yield_stress: tau_y,
            consistency: mu_p,
            flow_index: 1.0,
            regularisation: 1.0e4,
            max_viscosity: 1.0e6,
        };
        for e in [0.0, 0.01, 1.0, 50.0] {
            let (x, y) = (hb.effective_viscosity(e, 0.0), b.effective_viscosity(e, 0.0));
            assert!((x - y).abs() < 1e-12 * y, "{x} vs {y}");
        }
        // Shear-thinning power law: K γ̇^(n−1), capped at rest.
        let thin = HerschelBulkley { yield_stress: 0.0, flow_index: 0.5, ..hb };
        assert!((thin.effective_viscosity(2.0, 0.0) - mu_p * 4.0_f64.powf(-0.5)).abs() < 1e-12);
        assert_eq!(thin.effective_viscosity(0.0, 0.0), 1.0e6);
    }

    #[test]
    fn newtonian_is_constant() {
        let water = Material::Newtonian(Newtonian { viscosity: 1.0e-3 });
        for (e, p) in [(0.0, 0.0), (1.0e3, -5.0), (1.0e-9, 1.0e6)] {
            assert_eq!(water.effective_viscosity(e, p), 1.0e-3);
        }
        assert!(!water.needs_strain_rate());
        assert_eq!(water.max_viscosity(), 1.0e-3);
    }
}
