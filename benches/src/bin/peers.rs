//! The dam break of `cases/dam_break.ron` with salva2d's DFSPH solver, the peer that users of a
//! Rust particle code would pick instead: one thread, the same 1 m × 2 m column in a 4 m tank,
//! timed from the first step to the last. Prints one JSON object on stdout (the front series and
//! the cost); `cargo xtask bench --peers` runs it beside Silt's methods and scores both fronts with
//! the same metric.
//!
//! Built only with the `peers` feature (`cargo run --release -p silt-benches --features peers
//! --bin peers -- SPACING [SIM_TIME]`), so that the tests and CI never compile salva2d.
//!
//! The set-up is the one of `../shared/reference/peer_accuracy_cost/SOURCE.md`: cubic spline
//! kernel of radius 2 dx, XSPH viscosity 0.5, three layers of boundary particles, and a fixed time
//! step of dx / 20 m/s (1e-3 s at dx = 0.02 m; salva2d's adaptive step is disabled upstream).

use salva2d::LiquidWorld;
use salva2d::math::Vector;
use salva2d::object::interaction_groups::InteractionGroups;
use salva2d::object::{Boundary, Fluid};
use salva2d::solver::{DFSPHSolver, XSPHViscosity};
use std::process::ExitCode;
use std::time::Instant;

/// Column width a [m]; the column is 2a high against the wall at x = 0.
const COLUMN_WIDTH: f32 = 1.0;
/// Tank length [m].
const TANK_LENGTH: f32 = 4.0;
/// Wall height [m]: the far-wall run-up leaves it harmlessly (a peer particle that escapes is
/// not a failure, and the front is measured before the impact).
const WALL_HEIGHT: f32 = 3.0;
/// Boundary layers.
const LAYERS: usize = 3;
/// Time between two front samples [s].
const SAMPLE_INTERVAL: f64 = 0.005;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parse = |i: usize, default: Option<f64>| -> Option<f64> {
        args.get(i).map_or(default, |a| a.parse::<f64>().ok().filter(|v| v.is_finite() && *v > 0.0))
    };
    let (Some(spacing), Some(sim_time)) = (parse(0, None), parse(1, Some(1.0))) else {
        eprintln!("usage: peers SPACING_M [SIM_TIME_S]  (e.g. peers 0.02 1.0)");
        return ExitCode::from(2);
    };
    let dx = spacing as f32;
    let dt = dx / 20.0;
    let radius = dx / 2.0;
    // Kernel radius = radius × smoothing factor × 2 = 2 dx.
    let mut world = LiquidWorld::new(DFSPHSolver::<salva2d::kernel::CubicSplineKernel>::new(), radius, 2.0, 1.0);
    let columns = (COLUMN_WIDTH / dx).round() as usize;
    let rows = (2.0 * COLUMN_WIDTH / dx).round() as usize;
    let mut fluid_positions = Vec::with_capacity(columns * rows);
    for j in 0..rows {
        for i in 0..columns {
            fluid_positions.push(Vector::new((i as f32 + 0.5) * dx, (j as f32 + 0.5) * dx));
        }
    }
    let fluid_particles = fluid_positions.len();
    let mut fluid = Fluid::new(fluid_positions, radius, 1000.0, InteractionGroups::default());
    fluid.nonpressure_forces.push(Box::new(XSPHViscosity::new(0.5, 0.0)));
    let handle = world.add_fluid(fluid);
    let mut walls = Vec::new();
    let (nx, ny) = ((TANK_LENGTH / dx).round() as usize, (WALL_HEIGHT / dx).round() as usize);
    for k in 0..LAYERS {
        let offset = (k as f32 + 0.5) * dx;
        // Floor, corners included.
        for i in 0..nx + 2 * LAYERS {
            walls.push(Vector::new((i as f32 - LAYERS as f32 + 0.5) * dx, -offset));
        }
        for j in 0..ny {
            let y = (j as f32 + 0.5) * dx;
            walls.push(Vector::new(-offset, y));
            walls.push(Vector::new(TANK_LENGTH + offset, y));
        }
    }
    let boundary_particles = walls.len();
    let _ = world.add_boundary(Boundary::new(walls, InteractionGroups::default()));
    let gravity = Vector::new(0.0, -9.81);
    let kernel_radius = 2.0 * dx;
    let front = |world: &LiquidWorld| -> f64 {
        let positions = &world.fluids()[handle].positions;
        let mut on_floor: Vec<f64> =
            positions.iter().filter(|x| x.y <= kernel_radius).map(|x| f64::from(x.x)).collect();
        on_floor.sort_by(f64::total_cmp);
        silt_coupling::connected_front(&on_floor, f64::from(kernel_radius))
    };
    let steps = (sim_time / dt as f64).round() as usize;
    let sample_every = ((SAMPLE_INTERVAL / dt as f64).round() as usize).max(1);
    let mut series = vec![(0.0, front(&world))];
    let start = Instant::now();
    for step in 1..=steps {
        world.step(dt, &gravity);
        if step % sample_every == 0 || step == steps {
            series.push((step as f64 * dt as f64, front(&world)));
        }
    }
    let wall_seconds = start.elapsed().as_secs_f64();
    let escaped = world.fluids()[handle].positions.iter().filter(|x| !x.x.is_finite() || !x.y.is_finite()).count();
    let report = serde_json::json!({
        "solver": "salva2d",
        "version": "0.11.0",
        "scheme": "DFSPH",
        "spacing_m": spacing,
        "fluid_particles": fluid_particles,
        "boundary_particles": boundary_particles,
        "steps": steps,
        "dt_s": dt as f64,
        "simulated_time_s": steps as f64 * dt as f64,
        "wall_seconds": wall_seconds,
        "non_finite_particles": escaped,
        "column_width_m": COLUMN_WIDTH as f64,
        "back_wall_x_m": 0.0,
        "front": series,
    });
    println!("{report}");
    ExitCode::SUCCESS
}
