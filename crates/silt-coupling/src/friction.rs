//! The pressure that a pressure-dependent law (μ(I)) is given: reconstructed from the fully
//! supported particles, and for submerged sediment with the pore water's hydrostatic pressure
//! taken out.

use serde::{Deserialize, Serialize};
use silt_math::{Real, Vec2};
use silt_operators::{Stencil, Weight, compression_factor};
use silt_particles::Kind;

/// Which pressure the friction of a pressure-dependent law sees (METHOD.md §3).
///
/// Both choices start from a first-order reconstruction of the pressure,
/// `p̄_i = Σ_j w_ij (p_j + ∇p_j·(x_i − x_j)) / Σ_j w_ij` over the fluid particles `j` (i itself
/// included) whose kernel is full (`n_j ≥ 0.97 n0`), with `∇p_j` the corrected gradient
/// (exact for linear fields). Two defects of the particle pressure go away:
/// - at a free surface the MPS pressure of the top one or two rows is near zero (their kernel
///   is cut, so n < n0), far below the overburden: their friction μ(I) p would vanish and a heap
///   would slump to a fraction of its angle of repose; the reconstruction extrapolates the
///   pressure of the rows below, exact for a hydrostatic (linear) field;
/// - in a sheared layer the pressure alternates from row to row by ±15 % as rows slide over
///   each other; the friction follows the weighted mean instead.
///
/// What is reconstructed from a particle whose neighbours are all fully supported is not its
/// pressure but the mean normal stress of its pressure-gradient pairs (see
/// [`friction_pressure`]): the same on the lattice, but the weight of a sheared layer, whose
/// rows slide past one another, stands on a particle pressure 0.8 % above it.
///
/// A particle with no fully supported neighbour keeps its own pressure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum FrictionPressure {
    /// The reconstructed pressure itself: dry granular material, or when the pore fluid carries no
    /// load.
    #[default]
    Total,
    /// The effective, inter-granular pressure of submerged sediment: the reconstructed pressure minus
    /// the pore fluid's hydrostatic pressure `ρ_w |g_y| (η_w(x) − y)`, clamped at 0, where
    /// `η_w(x)` is the surface of the pore-fluid phase above x (the highest pore-fluid particle
    /// within one bin of 2 l0, plus l0/2). The dynamic part of the pore pressure (a passing
    /// wave's excess, pore-pressure build-up in a collapsing bed) is not removed: it loads the
    /// grains as if drained.
    SubmergedHydrostatic {
        /// Index of the pore-fluid phase.
        pore_phase: u16,
    },
}

/// A fluid particle whose number density is at least this fraction of n0 has a full kernel.
const FULL_SUPPORT: Real = 0.97;

/// Reusable buffers of the friction pressure.
#[derive(Debug, Default)]
pub(crate) struct FrictionScratch {
    /// The pressure each particle's law sees [Pa].
    pub pressure: Vec<Real>,
    /// Corrected pressure gradient of the fully supported particles [Pa/m].
    gradient: Vec<Vec2>,
    /// Mean normal stress of the fully supported particles' pair forces [Pa] (see
    /// [`friction_pressure`]).
    virial: Vec<Real>,
    /// Pore-fluid surface per x bin [m] (−∞ where the bin holds no pore fluid).
    levels: Vec<Real>,
}

/// Pore-fluid surface levels over x bins of width `bin`, from `x_min`.
pub(crate) fn surface_levels(
    positions: &[Vec2],
    in_pore_fluid: impl Fn(usize) -> bool,
    x_min: Real,
    x_max: Real,
    bin: Real,
    levels: &mut Vec<Real>,
) {
    let n_bins = (((x_max - x_min) / bin).ceil() as usize).max(1);
    levels.clear();
    levels.resize(n_bins, Real::NEG_INFINITY);
    for (i, x) in positions.iter().enumerate() {
        if in_pore_fluid(i) {
            let b = (((x.x - x_min) / bin).floor().max(0.0) as usize).min(n_bins - 1);
            levels[b] = levels[b].max(x.y);
        }
    }
}

/// The surface level above `x` from [`surface_levels`]: its own bin's, or where that bin is
/// empty the higher of its neighbours' (−∞ if all three are empty).
#[inline]
pub(crate) fn level_at(levels: &[Real], x: Real, x_min: Real, bin: Real) -> Real {
    let n = levels.len();
    let b = (((x - x_min) / bin).floor().max(0.0) as usize).min(n - 1);
    if levels[b] > Real::NEG_INFINITY {
        return levels[b];
    }
    let left = if b > 0 { levels[b - 1] } else { Real::NEG_INFINITY };
    let right = if b + 1 < n { levels[b + 1] } else { Real::NEG_INFINITY };
    left.max(right)
}

/// Fills `scratch.pressure` for every particle: for those that `reads(i)` (the fluid particles
/// of a phase whose law takes a pressure) the reconstruction below, for the others their own
/// pressure, so that a water body beside the sediment costs one scan of its neighbour lists;
/// `pore_unit_weight` is ρ_w |g_y| of the pore fluid [Pa/m], `x_range` the domain's x extent;
/// `source` the particles that carry pressure in the momentum equation's gradient and
/// `compression` its compression weight's number density, if any.
///
/// What is reconstructed is each fully supported particle's mean normal stress, the virial of
/// its pair forces, `π_i = (1/(2 s0)) Σ_j (p_i + p_j) f_i f_j |w'(r)| r` (the pressure-gradient
/// pairs, `f` the compression weight): `p_i` on a square lattice and for a linear field, but on
/// rows sliding past one another their moment `Σ |w'| r` averages 0.989 of the lattice's
/// (`s0`), so the weight of a sheared layer stands on a particle pressure 0.8 % above it (1 %
/// measured in the 24° incline's layer) while
/// the stress its pairs carry is the weight's; the friction follows the stress. Its pair mean
/// also takes out most of the row-to-row alternation of the particle pressure.
#[allow(clippy::too_many_arguments)]
pub(crate) fn friction_pressure<W: Weight>(
    stencil: &Stencil<'_, W>,
    pressure: &[Real],
    number_density: &[Real],
    source: &[bool],
    compression: Option<&[Real]>,
    kind: &[Kind],
    phase_of: impl Fn(usize) -> u16 + Sync,
    reads: impl Fn(usize) -> bool + Sync,
    choice: FrictionPressure,
    pore_unit_weight: Real,
    x_range: (Real, Real),
    scratch: &mut FrictionScratch,
) {
    use rayon::prelude::*;
    let l0 = stencil.reference.particle_spacing;
    let bin = 2.0 * l0;
    if let FrictionPressure::SubmergedHydrostatic { pore_phase } = choice {
        surface_levels(
            stencil.positions,
            |i| kind[i] == Kind::Fluid && phase_of(i) == pore_phase,
            x_range.0,
            x_range.1,
            bin,
            &mut scratch.levels,
        );
    }
    let levels = &scratch.levels;
    let n = pressure.len();
    let n0 = stencil.reference.n0;
    let full = |j: usize| kind[j] == Kind::Fluid && number_density[j] >= FULL_SUPPORT * n0;
    // ∇p of every fully supported fluid particle, corrected (M⁻¹ Σ (p_j − p_i) x_ij w/r²) over
    // its fully supported fluid and its wall neighbours (dummies carry no pressure, cut
    // particles a wrong one).
    scratch.gradient.resize(n, Vec2::zeros());
    scratch.virial.resize(n, 0.0);
    let virial_scale = 0.5 / stencil.reference.s0;
    scratch.gradient.par_iter_mut().zip(scratch.virial.par_iter_mut()).enumerate().with_min_len(512).for_each(
        |(i, (out, virial))| {
            *out = Vec2::zeros();
            *virial = pressure[i];
            // Only the particles a reading particle reconstructs from (its candidate neighbours
            // hold every one within the kernel) need their gradient and virial.
            if !full(i) || !(reads(i) || stencil.neighbours.of(i).iter().any(|&j| reads(j as usize))) {
                return;
            }
            let (mut mxx, mut mxy, mut myy, mut g) = (0.0, 0.0, 0.0, Vec2::zeros());
            let factor_i = compression_factor(compression, n0, i);
            let (mut stress, mut deep) = (0.0, true);
            stencil.for_each_pair(i, |j, x_ij, r2, w| {
                // Only values that are themselves right: fully supported fluid, and walls.
                if full(j) || kind[j] == Kind::Wall {
                    let c = w / r2;
                    mxx += x_ij.x * x_ij.x * c;
                    mxy += x_ij.x * x_ij.y * c;
                    myy += x_ij.y * x_ij.y * c;
                    g += x_ij * ((pressure[j] - pressure[i]) * c);
                }
                // A cut neighbour's pressure is not its stress (the MPS pressure of a free
                // surface's top rows is near zero): such a particle keeps its own pressure.
                deep &= kind[j] != Kind::Fluid || full(j);
                if source[j] {
                    let r = r2.sqrt();
                    let pair = (pressure[i] + pressure[j]) * (factor_i * compression_factor(compression, n0, j));
                    stress += pair * -stencil.weight.derivative(r) * r;
                }
            });
            if deep {
                *virial = stress * virial_scale;
            }
            let det = mxx * myy - mxy * mxy;
            if det > 1e-3 * 0.25 * n0 * n0 {
                *out = Vec2::new(myy * g.x - mxy * g.y, mxx * g.y - mxy * g.x) / det;
            }
        },
    );
    let (gradient, virial) = (&scratch.gradient, &scratch.virial);
    // Weight of a particle's own value: a neighbour's at one spacing.
    let self_weight = stencil.weight.weight(l0);
    scratch.pressure.resize(n, 0.0);
    scratch.pressure.par_iter_mut().enumerate().with_min_len(512).for_each(|(i, out)| {
        if kind[i] != Kind::Fluid || !reads(i) {
            *out = pressure[i];
            return;
        }
        let (mut sum, mut weight) = if full(i) { (virial[i] * self_weight, self_weight) } else { (0.0, 0.0) };
        stencil.for_each_pair(i, |j, x_ij, _, w| {
            if full(j) {
                // x_i − x_j = −x_ij.
                sum += (virial[j] - gradient[j].dot(&x_ij)) * w;
                weight += w;
            }
        });
        let reconstructed = if weight > 0.0 { sum / weight } else { pressure[i] };
        *out = match choice {
            FrictionPressure::Total => reconstructed.max(0.0),
            FrictionPressure::SubmergedHydrostatic { pore_phase } => {
                let x = stencil.positions[i];
                let surface = level_at(levels, x.x, x_range.0, bin) + 0.5 * l0;
                let pore = if phase_of(i) == pore_phase || surface == Real::NEG_INFINITY {
                    0.0
                } else {
                    pore_unit_weight * (surface - x.y).max(0.0)
                };
                (reconstructed - pore).max(0.0)
            }
        };
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_math::vec2;
    use silt_operators::{Kernel, Reference, number_density};
    use silt_particles::{NeighbourList, NeighbourSearch};

    const L0: Real = 0.01;
    const G: Real = 9.81;
    const RHO_W: Real = 1000.0;
    const RHO_S: Real = 1950.0;

    /// Saturated sediment (phase 1) in y < 0.2 m under water (phase 0) to 0.4 m, over x < 0.6 m;
    /// dry sediment alone (no water above) over 0.6 ≤ x < 1 m. Pressures are the total
    /// hydrostatic ones.
    fn column() -> (Vec<Vec2>, Vec<Real>, Vec<Kind>, Vec<u16>) {
        let (mut x, mut p, mut kind, mut phase) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for j in 0..40 {
            for i in 0..100 {
                let pos = vec2((i as Real + 0.5) * L0, (j as Real + 0.5) * L0);
                let wet = pos.x < 0.6;
                if !wet && pos.y > 0.2 {
                    continue;
                }
                let sediment = pos.y < 0.2;
                let total = if !wet {
                    RHO_S * G * (0.2 - pos.y)
                } else if sediment {
                    RHO_W * G * 0.2 + RHO_S * G * (0.2 - pos.y)
                } else {
                    RHO_W * G * (0.4 - pos.y)
                };
                x.push(pos);
                p.push(total);
                kind.push(Kind::Fluid);
                phase.push(u16::from(sediment));
            }
        }
        (x, p, kind, phase)
    }

    fn run(choice: FrictionPressure) -> (Vec<Vec2>, Vec<Real>) {
        let (x, p, kind, phase) = column();
        run_with(choice, x, p, kind, phase, false)
    }

    /// `zero_cut`: as MPS does, give no pressure to particles whose kernel is cut.
    fn run_with(
        choice: FrictionPressure,
        x: Vec<Vec2>,
        mut p: Vec<Real>,
        kind: Vec<Kind>,
        phase: Vec<u16>,
        zero_cut: bool,
    ) -> (Vec<Vec2>, Vec<Real>) {
        let weight = Kernel::Wendland1995.with_radius(2.1 * L0);
        let mut search = NeighbourSearch::new(vec2(-0.1, -0.1), vec2(1.1, 0.5), 2.1 * L0);
        let mut list = NeighbourList::new();
        search.build(&x, &mut list);
        let stencil =
            Stencil { neighbours: &list, positions: &x, weight, reference: Reference::from_lattice(&weight, L0) };
        let mut n = vec![0.0; x.len()];
        number_density(&stencil, &mut n);
        if zero_cut {
            let n0 = stencil.reference.n0;
            p.iter_mut().zip(&n).filter(|(_, n)| **n < FULL_SUPPORT * n0).for_each(|(p, _)| *p = 0.0);
        }
        let mut scratch = FrictionScratch::default();
        let source = vec![true; x.len()];
        friction_pressure(
            &stencil,
            &p,
            &n,
            &source,
            None,
            &kind,
            |i| phase[i],
            |_| true,
            choice,
            RHO_W * G,
            (0.0, 1.0),
            &mut scratch,
        );
        (x, scratch.pressure)
    }

    #[test]
    fn submerged_sediment_sees_its_buoyant_weight_only() {
        let (x, p_eff) = run(FrictionPressure::SubmergedHydrostatic { pore_phase: 0 });
        // The reconstruction reaches two kernel radii (a neighbour's gradient has its own reach).
        let reach = 2.0 * 2.1 * L0;
        let mut checked = 0;
        for (pos, p) in x.iter().zip(&p_eff) {
            // Away from the kernel's edges (bottom, sides, the wet–dry boundary, the interface).
            let interior = pos.y > reach && pos.x > reach && (pos.x - 0.6).abs() > reach && pos.x < 1.0 - reach;
            if !interior || pos.y > 0.2 - reach {
                continue;
            }
            let expected = if pos.x < 0.6 { (RHO_S - RHO_W) * G * (0.2 - pos.y) } else { RHO_S * G * (0.2 - pos.y) };
            assert!((p - expected).abs() < 1e-9 * RHO_S * G, "at {pos:?}: {p} against {expected}");
            checked += 1;
        }
        assert!(checked > 500);
        // At the interface the buoyant weight is small but not negative.
        assert!(p_eff.iter().all(|&p| p >= 0.0));
    }

    #[test]
    fn total_choice_reconstructs_a_linear_field_exactly() {
        let (x, p) = run(FrictionPressure::Total);
        let (_, total, _, _) = column();
        let reach = 2.0 * 2.1 * L0;
        for k in 0..x.len() {
            let pos = x[k];
            // The reconstruction is first order: exact for a linear field wherever the stencils it
            // reads (two kernel radii) are full.
            if pos.y > reach && pos.y < 0.2 - reach && pos.x > reach && pos.x < 0.6 - reach {
                assert!((p[k] - total[k]).abs() < 1e-9 * total[k], "at {pos:?}");
            }
        }
    }

    #[test]
    fn free_surface_rows_get_the_overburden_back() {
        // A dry layer 0.2 m deep whose top rows, as in MPS, carry no pressure (cut kernel):
        // the reconstruction from the rows below gives them ρ g (h − y), the top row included.
        let (mut x, mut p, mut kind, mut phase) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for j in 0..20 {
            for i in 0..60 {
                let pos = vec2((i as Real + 0.5) * L0, (j as Real + 0.5) * L0);
                x.push(pos);
                p.push(RHO_S * G * (0.2 - pos.y));
                kind.push(Kind::Fluid);
                phase.push(0);
            }
        }
        let (x, p_fric) = run_with(FrictionPressure::Total, x, p, kind, phase, true);
        for (pos, p) in x.iter().zip(&p_fric) {
            if pos.x > 0.05 && pos.x < 0.55 && pos.y > 0.05 {
                let exact = RHO_S * G * (0.2 - pos.y);
                assert!((p - exact).abs() < 1e-6 * RHO_S * G * 0.2, "at {pos:?}: {p} against {exact}");
            }
        }
    }

    #[test]
    fn on_rows_sliding_past_one_another_the_friction_sees_the_weight_the_pairs_carry() {
        // A block of rows, each shifted along x by a share `shift` of l0 against the one below,
        // under a hydrostatic pressure scaled so that the conservative gradient at the middle
        // balances the weight exactly, as a sheared layer's pressure settles: the particle
        // pressure is then above the weight (by 0.8 % over the registries), the friction
        // pressure, the mean normal stress of the pair forces, within 0.3 % of it.
        let weight = Kernel::Wendland1995.with_radius(2.1 * L0);
        let (m, unit_weight) = (24, RHO_S * G);
        let top = m as Real * L0;
        let middle = (m / 2) * m + m / 2;
        let (mut particle, mut friction) = (0.0, 0.0);
        let registries = 20;
        for k in 0..registries {
            let shift = k as Real / registries as Real;
            let x: Vec<Vec2> = (0..m)
                .flat_map(|j| {
                    (0..m).map(move |i| vec2((i as Real + (j as Real * shift).rem_euclid(1.0)) * L0, j as Real * L0))
                })
                .collect();
            let mut search = NeighbourSearch::new(vec2(-L0, -L0), vec2(top + 2.0 * L0, top + L0), 2.1 * L0);
            let mut list = NeighbourList::new();
            search.build(&x, &mut list);
            let reference = Reference::from_lattice(&weight, L0);
            let stencil = Stencil { neighbours: &list, positions: &x, weight, reference };
            let hydrostatic: Vec<Real> = x.iter().map(|x| unit_weight * (top - x.y)).collect();
            let all = vec![true; x.len()];
            let mut g = vec![Vec2::zeros(); x.len()];
            silt_operators::gradient_conservative(&stencil, &hydrostatic, &all, None, &mut g);
            // −∂p/∂y = ρg at the middle.
            let scale = unit_weight / -g[middle].y;
            let p: Vec<Real> = hydrostatic.iter().map(|p| p * scale).collect();
            let mut n = vec![0.0; x.len()];
            number_density(&stencil, &mut n);
            let kind = vec![Kind::Fluid; x.len()];
            let mut scratch = FrictionScratch::default();
            let unused = (0.0, 1.0);
            friction_pressure(
                &stencil,
                &p,
                &n,
                &all,
                None,
                &kind,
                |_| 0,
                |_| true,
                FrictionPressure::Total,
                0.0,
                unused,
                &mut scratch,
            );
            let overburden = hydrostatic[middle];
            particle += p[middle] / overburden / registries as Real;
            friction += scratch.pressure[middle] / overburden / registries as Real;
        }
        eprintln!("over the weight: particle pressure {particle:.5}, friction pressure {friction:.5}");
        assert!(particle > 1.006, "particle pressure over the weight {particle}");
        assert!((friction - 1.0).abs() < 3e-3, "friction pressure over the weight {friction}");
    }

    #[test]
    fn levels_fall_back_to_the_neighbouring_bins() {
        let pts = [vec2(0.05, 0.3), vec2(0.25, 0.5)];
        let mut levels = Vec::new();
        surface_levels(&pts, |_| true, 0.0, 0.4, 0.1, &mut levels);
        assert_eq!(levels.len(), 4);
        assert_eq!(level_at(&levels, 0.05, 0.0, 0.1), 0.3);
        assert_eq!(level_at(&levels, 0.15, 0.0, 0.1), 0.5, "empty bin: the higher neighbour");
        assert_eq!(level_at(&levels, 0.35, 0.0, 0.1), 0.5);
        let mut none = Vec::new();
        surface_levels(&pts, |_| false, 0.0, 0.4, 0.1, &mut none);
        assert_eq!(level_at(&none, 0.15, 0.0, 0.1), Real::NEG_INFINITY);
    }
}
