//! The same scene gives bit-identical states whatever the thread count: rows are gathered, and
//! every reduction (statistics, PPE error sums, the implicit viscous solve's dot products) uses
//! fixed chunks.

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
