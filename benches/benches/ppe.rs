//! Semi-implicit pressure on the dam break's initial state (slightly compressed so that the
//! right-hand side is not zero) at about 10k and 100k fluid particles: assembly alone, and a whole
//! solve (detection, assembly, factorisation or iteration) with each linear solver.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use silt_operators::{Stencil, number_density};
use silt_pressure::{Assembly, LinearSolver, PpeParams, PressureInput, PressureSolver, SemiImplicit, System};
use std::time::Duration;

fn ppe(c: &mut Criterion) {
    // As the CLI does: faer's own threads are not faster on two cores (see CRATES.md); the
    // particle loops use them instead.
    faer::set_global_parallelism(faer::Par::Seq);
    let mut group = c.benchmark_group("ppe");
    for n in [10_000usize, 100_000] {
        let sim = silt_benches::dam_break(n, 0);
        let p = &sim.particles;
        let (search, list) = silt_benches::neighbour_list(&sim);
        let stencil =
            Stencil { neighbours: &list, positions: &p.position, weight: sim.weight(), reference: sim.reference() };
        let mut n_star = vec![0.0; p.len()];
        number_density(&stencil, &mut n_star);
        // 0.1 % compression, deeper water more: a hydrostatic-like source.
        for (k, x) in p.position.iter().enumerate() {
            n_star[k] *= 1.0 + 1e-3 * (2.0 - x.y).max(0.0);
        }
        let input = PressureInput {
            stencil,
            order: search.cell_columns(),
            number_density: &n_star,
            velocity: &p.velocity,
            rest_density: &p.density,
            kind: &p.kind,
            dt: 5e-4,
            gravity: silt_math::vec2(0.0, -9.81),
            uniform_density: None,
            prescribed: None,
            applied_gradient: None,
        };
        let label = format!("{}k", n / 1000);
        group.throughput(Throughput::Elements(p.len() as u64));
        let params = PpeParams { system: System::Laplacian, ..PpeParams::default() };
        let mut assembly = Assembly::default();
        let mut scratch = Vec::new();
        group.bench_function(format!("assembly_{label}"), |b| {
            b.iter(|| {
                assembly.detect_free_surface(&input, &params);
                assembly.assemble(&input, &params, &mut scratch);
            })
        });
        for (name, solver) in [
            ("cholesky", LinearSolver::Cholesky),
            ("lu", LinearSolver::Lu),
            ("cg", LinearSolver::ConjugateGradient { rel_tolerance: 1e-8, max_iterations: 20_000 }),
        ] {
            let mut ppe = SemiImplicit::new(PpeParams { solver, ..params });
            let mut pressure = vec![0.0; p.len()];
            group.bench_function(format!("solve_{name}_{label}"), |b| {
                b.iter(|| {
                    // Cold start every time, so that CG is not flattered by its own last answer.
                    pressure.iter_mut().for_each(|v| *v = 0.0);
                    ppe.solve(&input, &mut pressure, None).expect("solvable");
                })
            });
        }
        let mut ppe = SemiImplicit::new(PpeParams::default());
        let mut pressure = vec![0.0; p.len()];
        group.bench_function(format!("solve_consistent_{label}"), |b| {
            b.iter(|| {
                pressure.iter_mut().for_each(|v| *v = 0.0);
                ppe.solve(&input, &mut pressure, None).expect("solvable");
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(3));
    targets = ppe
}
criterion_main!(benches);
