//! `cargo xtask bench --scaling`: the cost of one step against the particle count. The dam break
//! of `cases/dam_break.ron` (1 m × 2 m column) at about 10k, 100k and 1M fluid particles, with
//! each pressure method, in a one-thread rayon pool (cost per core). After warm-up steps that get
//! the flow under way, every step of a timed run is timed on its own; the report gives the median
//! step, the median cost per fluid particle-step, the pressure solve's iterations per step and each
//! cost over the smallest size's, as `target/bench/scaling.{csv,md}` and a chart (PNG and SVG).

use silt_particles::Kind;
use silt_plot::{Chart, Mark, Series};
use silt_pressure::Method;
use std::fmt::Write as _;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// Steps before the timing, and steps timed, per method: enough for a stable median, few enough
/// that 1M particles stay within minutes.
fn steps(method: Method) -> (usize, usize) {
    match method {
        Method::Wc => (40, 15),
        Method::Ppe => (20, 10),
    }
}

/// The PPE warms up to this simulated time as well [s]: its iterations depend on how far the
/// pressure has built up, and after a fixed number of steps (shorter ones at finer spacing) the
/// 1M run had barely started (one sweep per step after 40 steps against 9 at 10k). The WC step's
/// cost does not depend on the state.
const PPE_WARM_UP_TIME: f64 = 0.01;

/// One method at one size.
struct Point {
    method: Method,
    fluid_particles: usize,
    total_particles: usize,
    median_step_s: f64,
    /// Median over the timed steps of (step time / fluid particles) [s].
    median_per_particle_s: f64,
    mean_iterations: f64,
    bytes_per_particle: f64,
}

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) }
}

fn measure(n_fluid: usize, method: Method) -> Result<Point, String> {
    // The benchmarks' own dam break, switched to `method`.
    let mut sim = silt_benches::dam_break_with(n_fluid, 0, |scene| {
        *scene = scene.with_pressure_method(method).expect("the shipped dam break runs under both methods");
    });
    let (warm_up, timed) = steps(method);
    let fail = |d: silt_coupling::Divergence| format!("{method} at {n_fluid} particles diverged: {d}");
    let mut done = 0;
    while done < warm_up || (method == Method::Ppe && sim.time < PPE_WARM_UP_TIME) {
        sim.step().map_err(fail)?;
        done += 1;
    }
    let fluid = sim.particles.count(Kind::Fluid);
    let (mut times, mut per_particle, mut iterations) = (Vec::new(), Vec::new(), 0usize);
    for _ in 0..timed {
        let start = Instant::now();
        let report = sim.step().map_err(fail)?;
        let seconds = start.elapsed().as_secs_f64();
        iterations += report.pressure.iterations;
        times.push(seconds);
        per_particle.push(seconds / sim.particles.count(Kind::Fluid) as f64);
    }
    Ok(Point {
        method,
        fluid_particles: fluid,
        total_particles: sim.particles.len(),
        median_step_s: median(times),
        median_per_particle_s: median(per_particle),
        mean_iterations: iterations as f64 / timed as f64,
        bytes_per_particle: sim.heap_bytes() as f64 / sim.particles.len() as f64,
    })
}

/// Runs the study; see the module docs.
pub fn run(root: &Path, sizes: Vec<usize>, threads: usize) -> ExitCode {
    let sizes = if sizes.is_empty() { vec![10_000, 100_000, 1_000_000] } else { sizes };
    let pool = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(pool) => pool,
        Err(e) => {
            eprintln!("error: cannot start a {threads}-thread pool: {e}");
            return ExitCode::from(1);
        }
    };
    eprintln!(
        "scaling: the dam break at {} fluid particles, WC and PPE, {threads} thread(s)",
        sizes.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")
    );
    let mut points = Vec::new();
    for method in [Method::Wc, Method::Ppe] {
        for &n in &sizes {
            eprintln!("  {method} at about {n} fluid particles ...");
            match pool.install(|| measure(n, method)) {
                Ok(p) => {
                    eprintln!(
                        "    {} fluid: {:.2} ms per step, {:.1} ns per fluid particle-step, {:.1} iterations per step",
                        p.fluid_particles,
                        p.median_step_s * 1e3,
                        p.median_per_particle_s * 1e9,
                        p.mean_iterations
                    );
                    points.push(p);
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(1);
                }
            }
        }
    }
    let dir = root.join("target").join("bench");
    match write_report(&dir, &points, threads) {
        Ok(text) => {
            println!("{text}");
            println!("report: {}", dir.join("scaling.md").display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: cannot write the report in {}: {e}", dir.display());
            ExitCode::from(1)
        }
    }
}

fn write_report(dir: &Path, points: &[Point], threads: usize) -> Result<String, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir)?;
    let mut csv = String::from(
        "method,fluid_particles,total_particles,median_step_ms,ns_per_fluid_particle_step,cost_over_smallest,pressure_iterations_per_step,bytes_per_particle\n",
    );
    let mut md = format!(
        "# Step cost against particle count\n\nThe dam break (`cases/dam_break.ron`) under each method, {threads} thread(s); \
         medians over the timed steps after the warm-up (WC {} + {} steps, PPE {} steps and to t = {PPE_WARM_UP_TIME} s, then {}).\n\n\
         | method | fluid particles | median step [ms] | ns per fluid particle-step | over the smallest | pressure iterations per step | bytes per particle |\n\
         |---|---|---|---|---|---|---|\n",
        steps(Method::Wc).0,
        steps(Method::Wc).1,
        steps(Method::Ppe).0,
        steps(Method::Ppe).1
    );
    let mut cost = Vec::new();
    let mut iterations = Vec::new();
    for method in [Method::Wc, Method::Ppe] {
        let rows: Vec<&Point> = points.iter().filter(|p| p.method == method).collect();
        let Some(smallest) = rows.first().map(|p| p.median_per_particle_s) else { continue };
        for p in &rows {
            let ratio = p.median_per_particle_s / smallest;
            writeln!(
                csv,
                "{method},{},{},{:.4},{:.3},{ratio:.4},{:.2},{:.1}",
                p.fluid_particles,
                p.total_particles,
                p.median_step_s * 1e3,
                p.median_per_particle_s * 1e9,
                p.mean_iterations,
                p.bytes_per_particle
            )?;
            writeln!(
                md,
                "| {method} | {} | {:.2} | {:.1} | {ratio:.3} | {:.1} | {:.0} |",
                p.fluid_particles,
                p.median_step_s * 1e3,
                p.median_per_particle_s * 1e9,
                p.mean_iterations,
                p.bytes_per_particle
            )?;
        }
        let x = |p: &Point| (p.fluid_particles as f64).log10();
        cost.push(Series {
            name: format!("{method}"),
            points: rows.iter().map(|p| (x(p), p.median_per_particle_s * 1e9)).collect(),
            mark: Mark::LinePoints,
        });
        if method == Method::Ppe {
            iterations.push(Series {
                name: "PPE iterations per step".into(),
                points: rows.iter().map(|p| (x(p), p.mean_iterations)).collect(),
                mark: Mark::LinePoints,
            });
        }
    }
    let chart = |title: &str, y_label: &str, series: Vec<Series>| Chart {
        title: title.into(),
        x_label: "log10 of the fluid particle count".into(),
        y_label: y_label.into(),
        series,
        x_range: None,
        y_range: None,
    };
    let charts = [
        ("scaling_cost", chart("Step cost per fluid particle", "ns per fluid particle-step", cost)),
        ("scaling_iterations", chart("Pressure solve", "iterations per step", iterations)),
    ];
    for (stem, chart) in &charts {
        silt_plot::write_png(chart, &dir.join(format!("{stem}.png")), (900, 600))?;
        silt_plot::write_svg(chart, &dir.join(format!("{stem}.svg")), (900, 600))?;
        writeln!(md, "\n![{}]({stem}.png)", chart.title)?;
    }
    std::fs::write(dir.join("scaling.csv"), csv)?;
    std::fs::write(dir.join("scaling.md"), &md)?;
    Ok(md)
}
