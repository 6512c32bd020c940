//! A run split into slabs over several processes (here threads standing in for MPI ranks:
//! `silt_parallel::Threads`) gives the same bits as the whole domain on one process: every
//! particle's state, the time step and the energies at every step. See `silt_coupling::Split`.

use silt_parallel::Threads;
use silt_particles::Particles;
use silt_pressure::Method;
use silt_scene::{Scene, load};
use std::path::Path;

fn scene(case: &str, spacing: f64) -> Scene {
    scene_under(case, spacing, Method::Wc)
}

fn scene_under(case: &str, spacing: f64, method: Method) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases").join(case);
    load(&path).unwrap().with_pressure_method(method).unwrap().with_particle_spacing(spacing)
}

/// Every column of every particle, by id.
fn rows(p: &Particles) -> Vec<[u64; 8]> {
    let mut rows: Vec<[u64; 8]> = (0..p.len())
        .map(|i| {
            [
                p.id[i].0,
                p.position[i].x.to_bits(),
                p.position[i].y.to_bits(),
                p.velocity[i].x.to_bits(),
                p.velocity[i].y.to_bits(),
                p.pressure[i].to_bits(),
                p.number_density[i].to_bits(),
                p.viscosity[i].to_bits(),
            ]
        })
        .collect();
    rows.sort_unstable();
    rows
}

/// What a run gives: the particles at the end, and per step the time step, the kinetic and
/// potential energies, the largest speed and the free-surface count (bits).
type Outcome = (Vec<[u64; 8]>, Vec<[u64; 5]>);

fn figures(report: &silt_coupling::StepReport) -> [u64; 5] {
    let s = &report.stats;
    let free_surface = report.pressure.n_free_surface as u64;
    [report.dt.to_bits(), s.kinetic_energy.to_bits(), s.potential_energy.to_bits(), s.max_speed.to_bits(), free_surface]
}

fn one_process(scene: &Scene, steps: usize) -> Outcome {
    let mut sim = scene.build().unwrap().simulation;
    let per_step = (0..steps).map(|_| figures(sim.step().unwrap())).collect();
    (rows(&sim.particles), per_step)
}

/// The split run's outcome, and each process's particle count at the start and at the end.
fn split(scene: &Scene, steps: usize, ranks: usize) -> (Outcome, [Vec<usize>; 2]) {
    let world = Threads::world(ranks);
    let outcomes: Vec<Option<(Outcome, [Vec<usize>; 2])>> = std::thread::scope(|scope| {
        let handles: Vec<_> = world
            .into_iter()
            .map(|rank| {
                scope.spawn(move || {
                    let mut sim = scene.build().unwrap().simulation.split_over(Box::new(rank)).unwrap();
                    let counts = |sim: &mut silt_coupling::Simulation| {
                        sim.particles_per_process().map(|c| c.into_iter().map(|(own, _)| own).collect::<Vec<_>>())
                    };
                    let counts_at_start = counts(&mut sim);
                    let per_step: Vec<[u64; 5]> = (0..steps).map(|_| figures(sim.step().unwrap())).collect();
                    let counts_at_end = counts(&mut sim);
                    let all = sim.gather_particles()?;
                    Some(((rows(&all), per_step), [counts_at_start?, counts_at_end?]))
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(outcomes[1..].iter().all(Option::is_none), "only the first rank gathers");
    outcomes.into_iter().next().flatten().unwrap()
}

/// `case` at `spacing` for `steps` steps on each of `ranks` processes against one; with
/// `migrates`, particles must also have changed process by the end.
fn compare(case: &str, spacing: f64, steps: usize, ranks: &[usize], migrates: bool) {
    compare_scene(case, &scene(case, spacing), steps, ranks, migrates);
}

fn compare_scene(case: &str, scene: &Scene, steps: usize, ranks: &[usize], migrates: bool) {
    let (one_rows, one_steps) = one_process(scene, steps);
    for &r in ranks {
        let ((rows, per_step), [at_start, at_end]) = split(scene, steps, r);
        assert_eq!(rows.len(), one_rows.len(), "{case} on {r} ranks: particle count");
        let differing = rows.iter().zip(&one_rows).filter(|(a, b)| a != b).count();

        let first_step = per_step.iter().zip(&one_steps).position(|(a, b)| a != b);

        assert!(
            differing == 0 && first_step.is_none(),
            "{case} on {r} ranks: {differing} of {} particles differ; figures first differ at step {first_step:?}",
            rows.len()
        );
        // Particles crossed between slabs (or the slabs moved): the exchange was exercised.
        assert_eq!(at_start.iter().sum::<usize>(), one_rows.len());
        if migrates {
            assert_ne!(at_start, at_end, "{case} on {r} ranks: no particle changed process");
        }
    }
}

/// The WC dam break, long enough that the front crosses columns and slabs (particles migrate)
/// and the list is rebuilt and the store reordered many times: the same bits on 2, 3 and 4
/// ranks as on one.
#[test]
fn the_dam_break_split_over_ranks_is_bit_identical() {
    compare("dam_break.ron", 0.04, 1500, &[2, 3, 4], true);
}

/// The two-phase submarine landslide under WC: μ(I) sand with the effective friction pressure,
/// the rest density smoothed where the phases meet, the implicit viscous solve (its conjugate
/// gradient refreshing the halo at every product and summing over the processes): the same
/// bits on 2 and 3 ranks as on one. (Its particles barely leave their slabs in 400 steps; the
/// dam break tests the migration.)
#[test]
fn the_landslide_split_over_ranks_is_bit_identical() {
    compare("submarine_landslide.ron", 0.03, 400, &[2, 3], false);
}

/// The landslide with its water made a paste (10⁶ Pa·s) and its implicit viscous solve taken
/// to a relative residual of 1e-12, so that the conjugate gradient runs more iterations than the
/// halo has columns: an error entering at the halo's outer edge, one column per iteration, would
/// then reach the slab within one solve, unless the halo is refreshed before every product (as
/// it is). The same bits on 2 ranks as on one.
#[test]
fn a_long_implicit_solve_split_over_ranks_is_bit_identical() {
    // Both pair treatments of the sediment's law: the harmonic mean (the default) and the law
    // per pair, whose pairs read the halo's velocity gradients; and the local normalisation,
    // whose pairs read the halo's second moments.
    for (law_per_pair, local_normalisation) in [(false, false), (true, false), (false, true)] {
        let mut scene = scene("submarine_landslide.ron", 0.03);
        scene.physics.viscous_solver = silt_coupling::ViscousSolver::Implicit {
            tolerance: 1e-12,
            max_iterations: 500,
            balanced: true,
            law_per_pair,
            local_normalisation,
        };
        for fluid in &mut scene.fluids {
            if let silt_rheology::Material::Newtonian(water) = &mut fluid.rheology {
                water.viscosity = 1.0e6;
            }
        }
        let mut sim = scene.build().unwrap().simulation;
        let iterations = (0..20).map(|_| sim.step().unwrap().viscous_iterations).max().unwrap();
        let halo = scene.build().unwrap().simulation.split_over(Box::new(silt_parallel::OneProcess)).unwrap();
        let halo_columns = halo.split().unwrap().halo_columns();
        assert!(iterations > 2 * halo_columns, "{iterations} iterations, {halo_columns} halo columns");
        let label = format!(
            "submarine_landslide.ron (viscous water, law per pair {law_per_pair}, local normalisation {local_normalisation})"
        );
        compare_scene(&label, &scene, 60, &[2], false);
    }
}

/// The PPE dam break (the consistent system by the Chebyshev iteration, the defaults): each step
/// refreshes the pressure's halo and sums the density error over the processes' columns, so
/// the iteration counts and every pressure are one process's, to the bit, on 2, 3 and 4 ranks, with
/// the front crossing slabs.
#[test]
fn the_ppe_dam_break_split_over_ranks_is_bit_identical() {
    let scene = scene_under("dam_break.ron", 0.04, Method::Ppe);
    compare_scene("dam_break.ron (PPE)", &scene, 400, &[2, 3, 4], true);
}

/// The PPE's two Krylov iterations split: the landslide's MPRGP (its scene's `ppe`: the mixed
/// source, tolerance 1e-5; feasible steps are minima over the processes) and the restarted
/// conjugate gradient on the dam break. The same bits on 2 ranks as on one.
#[test]
fn the_ppe_krylov_iterations_split_over_ranks_are_bit_identical() {
    let landslide = scene_under("submarine_landslide.ron", 0.03, Method::Ppe);
    compare_scene("submarine_landslide.ron (PPE, MPRGP)", &landslide, 150, &[2], false);
    let mut dam_break = scene_under("dam_break.ron", 0.04, Method::Ppe);
    let silt_pressure::PressureScheme::Implicit(params) = &mut dam_break.pressure else { panic!("a PPE scene") };
    params.system = silt_pressure::System::Consistent {
        density_tolerance: 1e-4,
        max_density_error: silt_pressure::default_max_density_error(),
        max_iterations: 200,
        iteration: silt_pressure::ConsistentIteration::ConjugateGradient,
    };
    // At the scene's flow CFL number 0.4 this system diverges at l0 0.04 m (kinetic energy past
    // twice the released at t = 0.32 s); at 0.2 it runs.
    dam_break.time_step.flow_cfl = 0.2;
    compare_scene("dam_break.ron (PPE, conjugate gradient)", &dam_break, 200, &[2], false);
}

/// What a split run cannot take is refused at setup with the reason: the λ-Laplacian system.
#[test]
fn the_assembled_ppe_system_is_refused_on_a_split_run() {
    let mut scene = scene_under("dam_break.ron", 0.1, Method::Ppe);
    let silt_pressure::PressureScheme::Implicit(params) = &mut scene.pressure else { panic!("a PPE scene") };
    params.system = silt_pressure::System::Laplacian;
    // It has no incremental form, and its eq. 4 gradient takes no artificial viscosity.
    scene.splitting = silt_coupling::PressureSplitting::Relaxed { alpha: 1.0 };
    scene.physics.artificial_viscosity = silt_scene::ArtificialViscosity::Off;
    let refused = scene.build().unwrap().simulation.split_over(Box::new(silt_parallel::OneProcess));
    let message = refused.err().expect("refused").to_string();
    assert!(message.contains("λ-Laplacian"), "{message}");
}
