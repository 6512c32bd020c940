//! `cargo xtask bench --split`: a run split over processes (issue 17), measured and modelled.
//!
//! Strong scaling: the WC dam break at about 10⁶ fluid particles (spacing 1.4 mm), run by the
//! MPI build of `silt` (`cargo build --release --features mpi`, which this builds) on 1 process
//! with 1 thread (the baseline per core) and on R = 2 and 4 processes with 1 thread each, under
//! `mpirun` on this machine (shared-memory loopback). Each is run for 10 and for 40 steps, and
//! the difference gives the cost of 30 steps without the set-up, the first gather for output
//! and the final checkpoint. `summary.json`'s `split_timing` gives the exchanges' share: the halo
//! refresh of every step, the reductions, and the repartitions, whose rate per step is taken
//! from the dam break at the shipped spacing run to 0.5 s on 2 processes (the rate does not
//! depend on the spacing: the skin and the step both scale with it).
//!
//! The model: per process and step, the halo refresh sends the copies its neighbours keep, `H`
//! records (a slab's halo is `halo_columns` columns of the whole height: `H` does not shrink as
//! slabs narrow), a repartition every `1/f` steps sends its own `N/R`, and the reductions cost a
//! latency each; the halo is also computed twice, `H` over `N/R` more work. Fitted to the
//! 2-process run and extrapolated to 64 processes (strong: N = 10⁶; weak: N/R held at the
//! 2-process run's), it is charted with the measured points in `target/bench/split/split.{md,png,svg}`.
//! What limits it is the slab: `H` stays the domain's height while `N/R` falls, so at fixed N the
//! redundant share grows as R; a 2D decomposition would cut `H` to the perimeter of a square.

use silt_plot::{Chart, Mark, Series};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

/// Spacing of the 10⁶-particle dam break [m].
const SPACING: f64 = 0.0014;
/// Process counts run here.
const PROCESSES: [usize; 3] = [1, 2, 4];
/// The model's reach.
const LARGEST: usize = 64;

/// What a run's `summary.json` says.
#[derive(Clone, Debug, Default)]
struct Run {
    wall_seconds: f64,
    n_steps: f64,
    own: Vec<f64>,
    halo: Vec<f64>,
    halo_refresh: f64,
    repartition: f64,
    reductions: f64,
    repartitions: f64,
}

fn read_run(dir: &Path) -> Result<Run, String> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let number = |v: &serde_json::Value| v.as_f64().unwrap_or(0.0);
    let list = |key: &str| json[key].as_array().map(|a| a.iter().map(number).collect()).unwrap_or_default();
    let timing = &json["split_timing"];
    Ok(Run {
        wall_seconds: number(&json["wall_seconds"]),
        n_steps: number(&json["n_steps"]),
        own: list("particles_per_process"),
        halo: list("halo_copies_per_process"),
        halo_refresh: number(&timing["halo_refresh_seconds"]),
        repartition: number(&timing["repartition_seconds"]),
        reductions: number(&timing["reduction_seconds"]),
        repartitions: number(&timing["n_repartitions"]),
    })
}

/// Runs `silt run` on `processes` processes (1: no `mpirun`, one thread).
fn silt(root: &Path, processes: usize, args: &[String], out: &Path) -> Result<Run, String> {
    let silt = root.join("target/release/silt");
    let mut command = if processes == 1 {
        Command::new(&silt)
    } else {
        let mut c = Command::new("mpirun");
        c.args(["--allow-run-as-root", "--oversubscribe", "-n", &processes.to_string()]).arg(&silt);
        c
    };
    let _ = std::fs::remove_dir_all(out);
    let status = command
        .env("RAYON_NUM_THREADS", "1")
        .current_dir(root)
        .arg("run")
        .arg("cases/dam_break.ron")
        .args(args)
        .args(["--no-frames", "-q", "--out"])
        .arg(out)
        .status()
        .map_err(|e| format!("cannot start {}: {e} (mpirun comes with Open MPI: see README)", silt.display()))?;
    if !status.success() {
        return Err(format!("silt run on {processes} processes failed ({status})"));
    }
    read_run(out)
}

/// One process count's figures per step, from the 10- and 40-step runs.
#[derive(Clone, Debug)]
struct Point {
    processes: usize,
    step_s: f64,
    refresh_s: f64,
    reductions_s: f64,
    repartition_each_s: f64,
    own: f64,
    halo: f64,
}

/// Runs the study; see the module docs.
pub fn run(root: &Path) -> ExitCode {
    match study(root) {
        Ok(text) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn study(root: &Path) -> Result<String, String> {
    eprintln!("split: building silt with MPI (cargo build --release --features mpi)");
    let built = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(root)
        .args(["build", "--release", "--features", "mpi"])
        .status()
        .map_err(|e| format!("cannot run cargo: {e}"))?;
    if !built.success() {
        return Err("the MPI build failed: Open MPI's development files and libclang are needed (README, \"Runs over several processes\")".into());
    }
    let dir = root.join("target/bench/split");
    let mut points = Vec::new();
    for &r in &PROCESSES {
        eprintln!("split: the dam break at {SPACING} m on {r} process(es), 10 and 40 steps");
        let args =
            |steps: usize| vec!["--spacing".into(), SPACING.to_string(), "--max-steps".into(), steps.to_string()];
        let short = silt(root, r, &args(10), &dir.join(format!("r{r}_10")))?;
        let long = silt(root, r, &args(40), &dir.join(format!("r{r}_40")))?;
        let steps = long.n_steps - short.n_steps;
        let per = |a: f64, b: f64| (b - a) / steps;
        points.push(Point {
            processes: r,
            step_s: per(short.wall_seconds, long.wall_seconds),
            refresh_s: per(short.halo_refresh, long.halo_refresh),
            reductions_s: per(short.reductions, long.reductions),
            repartition_each_s: if long.repartitions > 0.0 { long.repartition / long.repartitions } else { 0.0 },
            own: long.own.iter().sum::<f64>() / long.own.len().max(1) as f64,
            halo: long.halo.iter().sum::<f64>() / long.halo.len().max(1) as f64,
        });
    }
    eprintln!("split: the repartitions' rate, the dam break at its shipped spacing to 0.5 s on 2 processes");
    let rate_run = silt(root, 2, &["--end-time".into(), "0.5".into()], &dir.join("rate"))?;
    let rate = rate_run.repartitions / rate_run.n_steps.max(1.0);
    write_report(&dir, &points, rate)
}

fn write_report(dir: &Path, points: &[Point], rate: f64) -> Result<String, String> {
    let io = |e: std::io::Error| e.to_string();
    let base = points.iter().find(|p| p.processes == 1).ok_or("no one-process run")?.step_s;
    let mut md = format!(
        "# A run split over processes\n\nThe WC dam break at {SPACING} m (about 10⁶ fluid particles), one thread per process, \
         on this machine ({} cores), per step over 30 steps (40-step run less 10-step run). Repartitions: {:.4} per step \
         (the dam break at its shipped spacing to 0.5 s on 2 processes).\n\n\
         | processes | step [s] | speed-up | efficiency | halo refresh [% of step] | repartitions [% of step] | reductions [% of step] | halo copies over own |\n\
         |---|---|---|---|---|---|---|---|\n",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        rate
    );
    for p in points {
        let share = |s: f64| 100.0 * s / p.step_s;
        writeln!(
            md,
            "| {} | {:.3} | {:.2} | {:.0} % | {:.1} | {:.1} | {:.1} | {:.3} |",
            p.processes,
            p.step_s,
            base / p.step_s,
            100.0 * base / p.step_s / p.processes as f64,
            share(p.refresh_s),
            share(p.repartition_each_s * rate),
            share(p.reductions_s),
            if p.own > 0.0 { p.halo / p.own } else { 0.0 }
        )
        .map_err(|e| e.to_string())?;
    }
    // The model, fitted to the 2-process run.
    let two = points.iter().find(|p| p.processes == 2).ok_or("no 2-process run")?;
    let n_total = two.own * 2.0;
    let work_per_particle = base / n_total;
    let bytes_rate = two.refresh_s / two.halo.max(1.0); // seconds per halo record sent
    let repartition_per_particle = two.repartition_each_s / two.own.max(1.0);
    let latency = two.reductions_s; // the step's reductions at 2 processes, ~ log2(R) latencies
    let model = |r: usize, own: f64| {
        let r_f = r as f64;
        let halo = two.halo; // the slab's halo: the domain's height, whatever the width
        let compute = work_per_particle * (own + halo);
        let refresh = bytes_rate * halo;
        let repartition = rate * repartition_per_particle * own;
        let reductions = latency * r_f.log2().max(1.0);
        (compute, refresh + repartition + reductions, halo / own)
    };
    let rs: Vec<usize> = (1..=6).map(|k| 1 << k).collect();
    let mut strong_comm = Vec::new();
    let mut strong_redundant = Vec::new();
    let mut weak_comm = Vec::new();
    writeln!(
        md,
        "\nModel (fitted to the 2-process run: {:.1} ns of work per particle-step, {:.1} ns per halo record refreshed, \
         {:.1} ns per particle dealt out at a repartition, {:.2} ms of reductions per step at 2 processes growing as log2 R), \
         to {LARGEST} processes:\n\n| processes | strong: exchanges [% of step] | strong: halo over own | weak: exchanges [% of step] |\n|---|---|---|---|",
        work_per_particle * 1e9,
        bytes_rate * 1e9,
        repartition_per_particle * 1e9,
        latency * 1e3
    )
    .map_err(|e| e.to_string())?;
    for &r in &rs {
        let (compute, comm, redundant) = model(r, n_total / r as f64);
        let (weak_compute, weak_c, _) = model(r, two.own);
        let strong = 100.0 * comm / (compute + comm);
        let weak = 100.0 * weak_c / (weak_compute + weak_c);
        writeln!(md, "| {r} | {strong:.1} | {redundant:.3} | {weak:.1} |").map_err(|e| e.to_string())?;
        let x = (r as f64).log2();
        strong_comm.push((x, strong));
        strong_redundant.push((x, 100.0 * redundant));
        weak_comm.push((x, weak));
    }
    let measured: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.processes > 1)
        .map(|p| {
            let comm = p.refresh_s + p.repartition_each_s * rate + p.reductions_s;
            ((p.processes as f64).log2(), 100.0 * comm / p.step_s)
        })
        .collect();
    md.push_str(
        "\nWhat limits it: the slab. Its halo is the domain's whole height, so at a fixed particle count the copies a process \
         computes twice grow as a share of its own with R (the strong column above); a 2D decomposition would bound them by \
         a square's perimeter. The step's refreshes go to the neighbours only; a repartition is an all-to-all, one message \
         per process pair, which the model leaves out. Measured points above 2 processes share this machine's cores.\n",
    );
    let chart = Chart {
        title: "Split run: exchanges and redundant work".into(),
        x_label: "log2 of the process count".into(),
        y_label: "% of a step (redundant: % of own particles)".into(),
        series: vec![
            Series { name: "model, strong (10^6)".into(), points: strong_comm, mark: Mark::Line },
            Series { name: "model, weak".into(), points: weak_comm, mark: Mark::Line },
            Series { name: "model, halo copies over own (strong)".into(), points: strong_redundant, mark: Mark::Line },
            Series { name: "measured, strong".into(), points: measured, mark: Mark::Points },
        ],
        x_range: None,
        y_range: None,
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    let file = |ext: &str| -> PathBuf { dir.join(format!("split.{ext}")) };
    silt_plot::write_png(&chart, &file("png"), (900, 600)).map_err(|e| e.to_string())?;
    silt_plot::write_svg(&chart, &file("svg"), (900, 600)).map_err(|e| e.to_string())?;
    writeln!(md, "\n![{}](split.png)", chart.title).map_err(|e| e.to_string())?;
    std::fs::write(file("md"), &md).map_err(io)?;
    Ok(md)
}
