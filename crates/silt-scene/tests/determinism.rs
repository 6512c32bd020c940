//! The same scene gives bit-identical states whatever the thread count (rows are gathered, and
//! every reduction (statistics, PPE error sums, the implicit solves' dot products) uses fixed
//! chunks) and, under WC, whatever the order of the particle store (neighbour rows in cell-then-id
//! order, the implicit solves' sums column by column of the grid in that order).

use silt_pressure::Method;
use silt_scene::load;
use std::path::Path;

/// Positions, velocities and pressures after `steps` steps of `case` (coarsened) under
/// `method`, in a pool of `threads` threads.
fn state(case: &str, method: Method, spacing: f64, steps: usize, threads: usize) -> Vec<u64> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases").join(case);
    let scene = load(&path).unwrap().with_pressure_method(method).unwrap().with_particle_spacing(spacing);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let mut sim = scene.build().unwrap().simulation;
        for _ in 0..steps {
            sim.step().unwrap();
        }
        let p = &sim.particles;
        // Ids, so that a different cell order would also show; the pore state when carried.
        let pore = |column: &[f64], i: usize| column.get(i).map_or(0, |v| v.to_bits());
        (0..p.len())
            .flat_map(|i| {
                [p.id[i].0, p.position[i].x.to_bits(), p.position[i].y.to_bits(), p.velocity[i].x.to_bits()]
                    .into_iter()
                    .chain([p.velocity[i].y.to_bits(), p.pressure[i].to_bits()])
                    .chain([pore(&p.solid_fraction, i), pore(&p.pore_pressure, i)])
            })
            .collect()
    })
}

#[test]
fn dam_break_is_bit_identical_on_one_and_three_threads() {
    for method in Method::ALL {
        assert!(
            state("dam_break.ron", method, 0.025, 40, 1) == state("dam_break.ron", method, 0.025, 40, 3),
            "{method}"
        );
    }
}

#[test]
fn two_phase_landslide_with_implicit_viscosity_is_bit_identical_on_one_and_three_threads() {
    // μ(I) sand, effective pressure, the implicit viscous solve.
    for method in Method::ALL {
        assert!(
            state("submarine_landslide.ron", method, 0.03, 20, 1)
                == state("submarine_landslide.ron", method, 0.03, 20, 3),
            "{method}"
        );
    }
}

#[test]
fn pore_pressure_and_dilatancy_are_bit_identical_on_one_and_three_threads() {
    // μ(I_v), the pore-pressure solve (its conjugate gradient's sums in fixed chunks), the
    // dilatancy friction.
    for method in Method::ALL {
        let (one, three) = (
            state("submerged_collapse_dense.ron", method, 0.006, 30, 1),
            state("submerged_collapse_dense.ron", method, 0.006, 30, 3),
        );
        assert!(one == three, "{method}");
    }
}

/// Positions, velocities, pressures (and the pore state) by id after `steps` more steps of
/// `case` (coarsened) under `method`, the store shuffled after the first 5 steps when
/// `shuffle`. The 45 steps stay short of the first periodic reorder (every 50 steps), so the
/// shuffled run keeps its order throughout.
fn state_by_id(case: &str, method: Method, spacing: f64, steps: usize, shuffle: bool) -> Vec<[u64; 7]> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases").join(case);
    let scene = load(&path).unwrap().with_pressure_method(method).unwrap().with_particle_spacing(spacing);
    let mut sim = scene.build().unwrap().simulation;
    for _ in 0..5 {
        sim.step().unwrap();
    }
    if shuffle {
        let mut state = sim.state();
        let n = state.particles.len();
        // A fixed pseudo-random permutation (Fisher–Yates on a linear congruential sequence).
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut seed: u64 = 0x2545_f491_4f6c_dd1d;
        for k in (1..n).rev() {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            order.swap(k, (seed >> 33) as usize % (k + 1));
        }
        state.particles.permute(&order);
        state.built_at = order.iter().map(|&k| state.built_at[k as usize]).collect();
        sim.restore(state).unwrap();
    }
    for _ in 0..steps {
        sim.step().unwrap();
    }
    let p = &sim.particles;
    let pore = |column: &[f64], i: usize| column.get(i).map_or(0, |v| v.to_bits());
    let mut rows: Vec<[u64; 7]> = (0..p.len())
        .map(|i| {
            [
                p.id[i].0,
                p.position[i].x.to_bits(),
                p.position[i].y.to_bits(),
                p.velocity[i].x.to_bits(),
                p.velocity[i].y.to_bits(),
                p.pressure[i].to_bits(),
                pore(&p.pore_pressure, i) ^ pore(&p.solid_fraction, i).rotate_left(1),
            ]
        })
        .collect();
    rows.sort_unstable();
    rows
}

/// The neighbour rows are in cell-then-id order and every reduction that feeds the state is
/// taken column by column of the grid in that order: a run whose store is shuffled continues
/// bit for bit as the unshuffled one (what a domain split over processes, each with its own
/// store, needs). Under WC, the dam break, the two-phase landslide with the implicit viscous
/// solve, and the dense submerged collapse with the pore-pressure solve.
#[test]
fn a_shuffled_store_continues_bit_for_bit() {
    for (case, spacing, steps) in [
        ("dam_break.ron", 0.025, 40),
        ("submarine_landslide.ron", 0.03, 40),
        ("submerged_collapse_dense.ron", 0.006, 40),
    ] {
        let (kept, shuffled) =
            (state_by_id(case, Method::Wc, spacing, steps, false), state_by_id(case, Method::Wc, spacing, steps, true));
        assert_eq!(kept.len(), shuffled.len(), "{case}");
        let differing = kept.iter().zip(&shuffled).filter(|(a, b)| a != b).count();
        assert!(differing == 0, "{case}: {differing} of {} particles differ", kept.len());
    }
}
