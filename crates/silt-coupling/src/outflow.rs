//! The sides of the domain box that no wall closes. Fluid that leaves through one of them (a
//! splash over a tank's open top, the run-up of a surge above its walls) has left the problem: it
//! is removed at the start of the next step and counted, and only a share beyond the scene's
//! health limit stops the run. Fluid past a side that a wall closes has gone through the wall (a
//! leak): that stays a divergence.

use serde::Serialize;
use silt_math::{Real, Vec2};
use silt_particles::{Kind, Particles};
use std::collections::HashMap;

/// Which sides of the domain box are open, in the order x min (left), x max (right), y min
/// (bottom), y max (top).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct OpenSides(pub [bool; 4]);

impl OpenSides {
    /// The sides' names, in the order of the flags.
    pub const NAMES: [&'static str; 4] = ["left (x min)", "right (x max)", "bottom (y min)", "top (y max)"];

    /// The sides of `domain` along which the boundary particles leave a gap: each side is
    /// sampled every `spacing`, and a sample is closed when a wall or dummy particle lies within
    /// `reach` of it. A side with one open sample counts as open (a side walled only in part is
    /// open where it is not). The sides along a periodic x are never open.
    pub fn find(particles: &Particles, domain: (Vec2, Vec2), spacing: Real, reach: Real, periodic_x: bool) -> Self {
        // Boundary particles binned in square cells of side `reach`: a sample's closest one is in
        // its own cell or the eight around it.
        let cell = |x: Vec2| ((x.x / reach).floor() as i64, (x.y / reach).floor() as i64);
        let mut cells: HashMap<(i64, i64), Vec<Vec2>> = HashMap::new();
        for i in 0..particles.len() {
            if particles.kind[i].is_boundary() {
                cells.entry(cell(particles.position[i])).or_default().push(particles.position[i]);
            }
        }
        let closed = |x: Vec2| {
            let (cx, cy) = cell(x);
            (cx - 1..=cx + 1).any(|i| {
                (cy - 1..=cy + 1).any(|j| cells.get(&(i, j)).is_some_and(|v| v.iter().any(|y| (y - x).norm() <= reach)))
            })
        };
        let (lo, hi) = domain;
        let side_open = |from: Vec2, to: Vec2| {
            let length = (to - from).norm();
            let samples = (length / spacing).ceil().max(1.0) as usize;
            (0..=samples).any(|k| !closed(from + (to - from) * (k as Real / samples as Real)))
        };
        let corners = [Vec2::new(lo.x, lo.y), Vec2::new(hi.x, lo.y), Vec2::new(hi.x, hi.y), Vec2::new(lo.x, hi.y)];
        let [bl, br, tr, tl] = corners;
        OpenSides([
            !periodic_x && side_open(bl, tl),
            !periodic_x && side_open(br, tr),
            side_open(bl, br),
            side_open(tl, tr),
        ])
    }

    /// Whether any side is open.
    pub fn any(&self) -> bool {
        self.0.iter().any(|&o| o)
    }

    /// The sides of `domain` that `x` lies beyond, as flags in the order of [`OpenSides`].
    #[inline]
    pub fn beyond(x: Vec2, domain: (Vec2, Vec2)) -> [bool; 4] {
        let (lo, hi) = domain;
        [x.x < lo.x, x.x > hi.x, x.y < lo.y, x.y > hi.y]
    }

    /// Whether `x` lies beyond a closed side of `domain` (it went through a wall).
    #[inline]
    pub fn beyond_closed(&self, x: Vec2, domain: (Vec2, Vec2)) -> bool {
        Self::beyond(x, domain).iter().zip(&self.0).any(|(&b, &open)| b && !open)
    }

    /// The open sides' names, joined (empty when none is open).
    pub fn describe(&self) -> String {
        Self::NAMES.iter().zip(&self.0).filter(|(_, open)| **open).map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
    }
}

/// The domain box and its open sides, with the margin past a closed side that a particle may
/// press onto the wall layer before it counts as gone through the wall.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Bounds {
    pub domain: (Vec2, Vec2),
    pub margin: Real,
    pub sides: OpenSides,
}

impl Bounds {
    /// Whether `x` went through a wall: past a closed side by more than the margin.
    #[inline]
    pub fn leaked(&self, x: Vec2) -> bool {
        let m = Vec2::repeat(self.margin);
        self.sides.beyond_closed(x, (self.domain.0 - m, self.domain.1 + m))
    }

    /// Whether `x` is leaving through an open side: past one, and past no closed side by more
    /// than the margin (a particle above an open top while pressed onto the wall layer beside it,
    /// as the run-up along a wall is, leaves; one through the wall does not).
    #[inline]
    pub fn leaving(&self, x: Vec2) -> bool {
        if !self.sides.any() {
            return false;
        }
        let past_open = OpenSides::beyond(x, self.domain).iter().zip(&self.sides.0).any(|(&b, &open)| b && open);
        past_open && !self.leaked(x)
    }
}

/// Whether particle `i` is fluid leaving through an open side of `bounds`.
#[inline]
pub(crate) fn lost(particles: &Particles, i: usize, bounds: &Bounds) -> bool {
    particles.kind[i] == Kind::Fluid && bounds.leaving(particles.position[i])
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_particles::{BodyId, NewParticle, PhaseId};

    fn wall(p: &mut Particles, x: Real, y: Real) {
        p.push(NewParticle {
            kind: Kind::Wall,
            phase: PhaseId(0),
            body: BodyId(0),
            position: Vec2::new(x, y),
            velocity: Vec2::zeros(),
            density: 1000.0,
            viscosity: 1e-3,
            tracer: 0,
        });
    }

    fn leaving_or_leaked(bounds: &Bounds, x: Real, y: Real) -> (bool, bool) {
        let x = Vec2::new(x, y);
        (bounds.leaving(x), bounds.leaked(x))
    }

    #[test]
    fn a_tank_is_open_at_the_top_only() {
        // A 1 m × 1 m tank of wall particles every 0.1 m, 0.05 m outside the box.
        let mut p = Particles::new();
        for k in 0..=10 {
            let s = k as Real * 0.1;
            wall(&mut p, -0.05, s);
            wall(&mut p, 1.05, s);
            wall(&mut p, s, -0.05);
        }
        let domain = (Vec2::new(0.0, 0.0), Vec2::new(1.0, 1.0));
        let sides = OpenSides::find(&p, domain, 0.1, 0.15, false);
        assert_eq!(sides, OpenSides([false, false, false, true]));
        assert_eq!(sides.describe(), "top (y max)");
        // Over the top: leaving; through the right wall, or past it by more than the margin
        // beside the top: a leak; inside: neither.
        let bounds = Bounds { domain, margin: 0.05, sides };
        assert_eq!(leaving_or_leaked(&bounds, 0.99, 1.01), (true, false));
        assert_eq!(leaving_or_leaked(&bounds, 1.08, 0.5), (false, true));
        assert_eq!(leaving_or_leaked(&bounds, 1.08, 1.01), (false, true));
        assert_eq!(leaving_or_leaked(&bounds, 0.5, 0.5), (false, false));
        // Above the top while pressed onto the right wall's layer (within the margin): leaving.
        assert_eq!(leaving_or_leaked(&bounds, 1.02, 1.01), (true, false));
        // Periodic in x: neither end is open even without walls.
        let floor_only = {
            let mut q = Particles::new();
            for k in 0..=10 {
                wall(&mut q, k as Real * 0.1, -0.05);
            }
            q
        };
        assert_eq!(OpenSides::find(&floor_only, domain, 0.1, 0.15, true), OpenSides([false, false, false, true]));
        assert_eq!(OpenSides::find(&floor_only, domain, 0.1, 0.15, false), OpenSides([true, true, false, true]));
    }
}
