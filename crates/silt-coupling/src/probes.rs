//! Probes: quantities observed at points or over the fluid, written each diagnostics row.

use crate::Simulation;
use serde::{Deserialize, Serialize};
use silt_math::{Real, vec2};
use silt_operators::Weight;
use silt_particles::Kind;

/// A quantity observed during a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Probe {
    /// Largest x of fluid particle centres [m] (the surge front of a dam break moving in +x).
    SurgeFront,
    /// The leading edge of the connected body of fluid on a floor [m]: the fluid centres within
    /// r_e above the floor, taken in order of x from the rearmost; the front is the last before
    /// a gap wider than r_e. A droplet or a jet's spray ahead of the surge does not count, where
    /// [`Probe::SurgeFront`] would follow it.
    ConnectedFront {
        /// Height of the floor's surface [m].
        floor_y: Real,
    },
    /// Largest y of fluid particle centres with `x_min ≤ x ≤ x_max` [m] (the residual column
    /// height of a dam break, in a band by the back wall).
    ColumnHeight {
        /// Left edge of the band [m].
        x_min: Real,
        /// Right edge of the band [m].
        x_max: Real,
    },
    /// Pressure [Pa] at a point: the kernel-weighted mean `Σ p_j w_j / Σ w_j` over fluid and wall
    /// particles within `r_e` (0 where none is, i.e. dry).
    Pressure {
        /// Point [m].
        point: (Real, Real),
    },
    /// Excess pore pressure [Pa] at a point (a base sensor under a sediment): the
    /// kernel-weighted mean of the sediment's excess pore pressure over the fluid particles
    /// within `r_e` that carry one (0 where none is, or without the pore-pressure module).
    PorePressure {
        /// Point [m].
        point: (Real, Real),
    },
    /// Largest x of the centres of one phase's particles [m] (the front of a slide moving in
    /// +x), −∞ when the phase has none.
    PhaseFront {
        /// Index of the phase in the scene's `fluids`.
        phase: u16,
    },
    /// Number of one phase's particles (its mass, in particle masses).
    PhaseCount {
        /// Index of the phase in the scene's `fluids`.
        phase: u16,
    },
    /// Volume per unit depth [m²] that has crossed one open boundary so far (entered at an inlet,
    /// left at an outlet or a sink): the particles counted times l0². Its slope is the discharge.
    OpenBoundaryVolume {
        /// Index into the scene's `open_boundaries`.
        boundary: u16,
    },
    /// Water level [m]: the top of the water standing in the gauge's column, the fluid particle
    /// centres within a spacing of `x` connected upward from the lowest one with no gap
    /// wider than `r_e`, plus half a spacing (the top of the last particle); 0 where dry. Drops
    /// falling through the column above the water do not count (as for the dam-break front,
    /// [`Probe::ConnectedFront`]): with the highest particle instead, the Lobovsky run-up's spray
    /// read 2.3 H at a gauge whose water stood at 0.2 H.
    WaterLevel {
        /// Abscissa [m].
        x: Real,
    },
}

impl Probe {
    /// The column name in `diagnostics.csv`.
    pub fn column_name(&self, index: usize) -> String {
        match self {
            Probe::SurgeFront => format!("probe{index}_surge_front_m"),
            Probe::ConnectedFront { .. } => format!("probe{index}_connected_front_m"),
            Probe::ColumnHeight { .. } => format!("probe{index}_column_height_m"),
            Probe::Pressure { .. } => format!("probe{index}_pressure_pa"),
            Probe::PorePressure { .. } => format!("probe{index}_pore_pressure_pa"),
            Probe::WaterLevel { .. } => format!("probe{index}_water_level_m"),
            Probe::PhaseFront { phase } => format!("probe{index}_phase{phase}_front_m"),
            Probe::PhaseCount { phase } => format!("probe{index}_phase{phase}_count"),
            Probe::OpenBoundaryVolume { boundary } => format!("probe{index}_open{boundary}_volume_m2"),
        }
    }

    /// The probe's value in the current state.
    pub fn evaluate(&self, sim: &Simulation) -> Real {
        let p = &sim.particles;
        let fluid = || (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid);
        match *self {
            Probe::SurgeFront => fluid().map(|i| p.position[i].x).fold(Real::NEG_INFINITY, Real::max),
            Probe::ConnectedFront { floor_y } => {
                let r_e = sim.weight().influence_radius();
                let mut on_floor: Vec<Real> =
                    fluid().filter(|&i| p.position[i].y - floor_y <= r_e).map(|i| p.position[i].x).collect();
                on_floor.sort_by(Real::total_cmp);
                connected_front(&on_floor, r_e)
            }
            Probe::ColumnHeight { x_min, x_max } => fluid()
                .filter(|&i| p.position[i].x >= x_min && p.position[i].x <= x_max)
                .map(|i| p.position[i].y)
                .fold(0.0, Real::max),
            Probe::Pressure { point } => {
                let point = vec2(point.0, point.1);
                let w = sim.weight();
                let (mut sum_pw, mut sum_w) = (0.0, 0.0);
                for i in 0..p.len() {
                    if p.kind[i] == Kind::Dummy {
                        continue;
                    }
                    let r = (p.position[i] - point).norm();
                    if r < w.influence_radius() && r > 0.0 {
                        let wi = w.weight(r);
                        sum_pw += wi * p.pressure[i];
                        sum_w += wi;
                    }
                }
                if sum_w > 0.0 { sum_pw / sum_w } else { 0.0 }
            }
            Probe::PorePressure { point } => {
                let Some(sediment) = sim.pore_sediment_phase() else { return 0.0 };
                let point = vec2(point.0, point.1);
                let w = sim.weight();
                let (mut sum_pw, mut sum_w) = (0.0, 0.0);
                for i in fluid().filter(|&i| p.phase[i].0 == sediment) {
                    let r = (p.position[i] - point).norm();
                    if r < w.influence_radius() {
                        let wi = w.weight(r);
                        sum_pw += wi * p.pore_pressure[i];
                        sum_w += wi;
                    }
                }
                if sum_w > 0.0 { sum_pw / sum_w } else { 0.0 }
            }
            Probe::PhaseFront { phase } => {
                fluid().filter(|&i| p.phase[i].0 == phase).map(|i| p.position[i].x).fold(Real::NEG_INFINITY, Real::max)
            }
            Probe::PhaseCount { phase } => fluid().filter(|&i| p.phase[i].0 == phase).count() as Real,
            Probe::OpenBoundaryVolume { boundary } => {
                let l0 = sim.reference().particle_spacing;
                sim.open_crossings().get(boundary as usize).map_or(Real::NAN, |&c| c as Real * l0 * l0)
            }
            Probe::WaterLevel { x } => {
                let l0 = sim.reference().particle_spacing;
                let half = 0.5 * l0;
                // The particles within a spacing of the gauge: in a strip one spacing wide the
                // water of a disordered flow showed gaps of three spacings (H1 of the Lobovsky
                // case read 0.1 H for 0.8 H). The margin keeps the lattice's columns at exactly
                // x ± l0 in, whatever the rounding.
                let reach = l0 * (1.0 + 1e-9);
                let mut heights: Vec<Real> =
                    fluid().filter(|&i| (p.position[i].x - x).abs() <= reach).map(|i| p.position[i].y).collect();
                if heights.is_empty() {
                    return 0.0;
                }
                heights.sort_by(Real::total_cmp);
                connected_front(&heights, sim.weight().influence_radius()) + half
            }
        }
    }
}

/// The last of sorted abscissae `xs` before the first gap wider than `gap` (−∞ when empty): the
/// leading edge of the water connected along a floor, from the abscissae of the particles near
/// it (what [`Probe::ConnectedFront`] reads; the peer benchmark reads other codes' fronts with it).
pub fn connected_front(xs: &[Real], gap: Real) -> Real {
    let Some(&first) = xs.first() else { return Real::NEG_INFINITY };
    let mut front = first;
    for &x in &xs[1..] {
        if x - front > gap {
            break;
        }
        front = x;
    }
    front
}

#[cfg(test)]
mod tests {
    use super::connected_front;

    #[test]
    fn the_front_stops_at_the_first_gap() {
        assert_eq!(connected_front(&[0.0, 0.1, 0.2, 0.5, 0.6], 0.15), 0.2);
        assert_eq!(connected_front(&[0.0, 0.1, 0.2], 0.15), 0.2);
        assert_eq!(connected_front(&[0.3], 0.15), 0.3);
        assert_eq!(connected_front(&[], 0.15), f64::NEG_INFINITY);
    }
}
