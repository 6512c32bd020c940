//! `cargo xtask`: the project's tasks.
//!
//! - `validate [--quick | --full] [--case NAME] [--report DIR] [--method wc|ppe] [--bless]
//!   [--jobs N]`: runs the validation cases, N at a time (default one per core, each on one
//!   thread), under both pressure methods (or the given ones), writes `DIR/validation.json` and
//!   `DIR/validation.md`, exits 1 when a metric misses its tolerance.
//! - `stability [--quick] [--report DIR] [--sweep NAME]`: the stability maps of both pressure
//!   methods (`DIR/stability.json`, `stability.md`, `stability_<sweep>.png/.svg`).
//! - `bench`: runs the criterion benchmarks and prints particle-steps per second, then times the
//!   whole dam break with each pressure method; `--filter F` runs only the criterion benchmarks
//!   matching F, `--end-to-end [--sim-time T]` only the dam break, `--modules` only the
//!   overhead of the physics modules on a Newtonian step (compiled in against compiled out),
//!   `--consistency` only the share particle shifting adds to a WC step (alternating runs),
//!   `--peers [--spacing L0] [--method M]` only the dam break beside the DFSPH peers, one thread
//!   each (see `peers.rs`), `--scaling [--size N] [--threads T]` only the step's cost at 10k,
//!   100k and 1M fluid particles (see `scaling.rs`), `--split` only a run split over processes
//!   under `mpirun`, measured and modelled to 64 processes (see `split.rs`).
//!
//! The alias in `.cargo/config.toml` builds this in release mode, since validation runs physics.

mod peers;
mod scaling;
mod split;

use clap::{Parser, Subcommand};
use silt_pressure::Method;
use silt_validation::{Status, ValidateOptions, Verdict};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

#[derive(Parser)]
#[command(name = "cargo xtask")]
struct Cli {
    #[command(subcommand)]
    command: Task,
}

#[derive(Subcommand)]
enum Task {
    /// Run the validation cases and write the reports.
    Validate {
        /// Coarse resolution and short runs (what CI runs; under 10 minutes on 2 cores).
        #[arg(long, conflicts_with = "full")]
        quick: bool,
        /// The cases at their own (the paper's) resolutions and end times, with the finer
        /// spacings of each refinement study: hours on 2 cores, for an afternoon's background run.
        /// This is the default when --quick is not given.
        #[arg(long)]
        full: bool,
        /// Only this case (a folder name under validation/).
        #[arg(long)]
        case: Vec<String>,
        /// Report directory.
        #[arg(long, default_value = "out/validation")]
        report: PathBuf,
        /// Pressure methods to run every case with (`wc`, `ppe`; repeat for both). Default: both,
        /// each case's records side by side in the report.
        #[arg(long, value_enum)]
        method: Vec<Method>,
        /// Rewrite the regression goldens (validation/<case>/golden_<method>.csv) from this run
        /// instead of comparing with them. Only with --quick; on purpose only, after checking that
        /// a change of results is intended.
        #[arg(long, requires = "quick")]
        bless: bool,
        /// Run this many cases at once, each on its share of the cores (default: one job per
        /// core, or per RAYON_NUM_THREADS, each run on one thread, which on two cores takes half the time of one job on
        /// both: a small case's steps are too short to split over threads). A run's results do
        /// not depend on its thread count, so every figure and golden is the same whatever
        /// `--jobs`; the wall times, and the costs a `--bless` keeps in
        /// validation/accuracy_cost.json, are of the threads each run had (in the report).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Sweep the time step, sound speed, density ratio and viscosity cap with each pressure
    /// method; classify every run stable, noisy or diverged; write the maps (PNG, SVG) and
    /// `stability.json` / `stability.md`.
    Stability {
        /// Coarse, short runs, five values per sweep (a few minutes).
        #[arg(long)]
        quick: bool,
        /// Report directory.
        #[arg(long, default_value = "out/stability")]
        report: PathBuf,
        /// Only these sweeps (`time_step`, `sound_speed`, `density_ratio`, `viscosity_cap`).
        #[arg(long)]
        sweep: Vec<String>,
    },
    /// Run the criterion benchmarks and print particle-steps per second, then time the whole dam
    /// break with each pressure method.
    Bench {
        /// Only the criterion benchmarks whose name contains this.
        #[arg(long)]
        filter: Option<String>,
        /// Only the whole dam break (cases/dam_break.ron, 1 m × 2 m column) at about 20,000 fluid
        /// particles with each pressure method: wall seconds per simulated second, and the front
        /// and column-height errors of the same run.
        #[arg(long)]
        end_to_end: bool,
        /// Simulated time of the end-to-end runs [s].
        #[arg(long, default_value_t = 1.0)]
        sim_time: f64,
        /// Only the modules-overhead benchmark: the single-phase Newtonian dam-break step built
        /// with the physics modules compiled in and compiled out, alternately, four times each; prints
        /// the ratio of the medians (target ≤ 1.05).
        #[arg(long)]
        modules: bool,
        /// Only the cost of particle shifting: the consistency bench's WC dam-break step at 10k
        /// fluid particles without and with it, alternately, seven times each on one thread;
        /// prints the shifting step's share over the plain one, the median of the rounds'
        /// ratios (issue 14's target ≤ 30 %).
        #[arg(long)]
        consistency: bool,
        /// Only the dam break beside the peers, one thread each, in this one invocation: Silt's
        /// methods and salva2d's DFSPH (built from its crate, with silt-benches' `peers`
        /// feature), and SPlisHSPlasH's DFSPH when Python's `pysplishsplash` imports; wall
        /// seconds per simulated second, steps, the front-speed error and Silt over the faster
        /// peer. Writes the peers' points of the accuracy–cost chart
        /// (validation/dam_break/peers_measured.csv, with the date and machine).
        #[arg(long)]
        peers: bool,
        /// Spacings of `--peers` [m] (repeat; default 0.02 and 0.01).
        #[arg(long)]
        spacing: Vec<f64>,
        /// Silt's methods in `--peers` (default both).
        #[arg(long, value_enum)]
        method: Vec<Method>,
        /// Only the step's cost against the particle count: the dam break at about 10k, 100k and
        /// 1M fluid particles with each method, every step of a short run timed; the median cost
        /// per fluid particle-step, the pressure iterations per step, and a chart (PNG, SVG) in
        /// target/bench/ (about 10 minutes).
        #[arg(long)]
        scaling: bool,
        /// Fluid particle counts of `--scaling` (repeat; default 10000, 100000 and 1000000).
        #[arg(long)]
        size: Vec<usize>,
        /// Threads of `--scaling` (default 1: the cost per core).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Only a run split over processes: the WC dam break at about 10⁶ fluid particles on 1,
        /// 2 and 4 processes under `mpirun` (builds `silt` with `--features mpi`; needs Open
        /// MPI), the exchanges' share of a step, and a model of both to 64 processes, charted
        /// in target/bench/split/split.{md,png,svg} (about 5 minutes).
        #[arg(long)]
        split: bool,
    },
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."))
}

fn validate(
    quick: bool,
    cases: Vec<String>,
    report: PathBuf,
    methods: Vec<Method>,
    bless: bool,
    jobs: Option<usize>,
) -> ExitCode {
    let root = workspace_root();
    // A summary of some cases only would drop the others from the kept copy.
    let partial = !cases.is_empty() || !methods.is_empty();
    let names = if cases.is_empty() {
        match silt_validation::case_names(&root) {
            Ok(n) => n,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        }
    } else {
        cases
    };
    // One job per thread of the global pool (RAYON_NUM_THREADS bounds the whole validation), and
    // no more jobs than cases: a single case keeps its progress bar and every thread.
    let jobs = jobs.unwrap_or_else(rayon::current_num_threads).min(names.len()).max(1);
    let options = ValidateOptions {
        root: root.clone(),
        quick,
        report_dir: report.clone(),
        // Several bars at once would overwrite one another.
        progress: jobs == 1,
        particle_spacing: None,
        bless,
    };
    let methods = if methods.is_empty() { Method::ALL.to_vec() } else { methods };
    let records = match run_cases(&names, &methods, &options, jobs) {
        Ok(records) => records,
        Err((name, e)) => {
            eprintln!("error: case {name}: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = silt_validation::write_reports(&report, &records) {
        eprintln!("error: cannot write the report in {}: {e}", report.display());
        return ExitCode::from(2);
    }
    if bless && !partial {
        // `silt check` suggests spacings from this copy, so that a fresh clone has it.
        let kept = root.join("validation").join(silt_validation::ACCURACY_FILE);
        let summary = serde_json::to_vec_pretty(&silt_validation::accuracy_summary(&records)).unwrap_or_default();
        if let Err(e) = std::fs::write(&kept, summary) {
            eprintln!("error: cannot write {}: {e}", kept.display());
            return ExitCode::from(2);
        }
        eprintln!("validate: accuracy summary rewritten: {}", kept.display());
    }
    // A case whose reference data is absent, or that has no tolerance, is neither passed nor
    // failed: it is reported as such, counted as skipped, and does not decide the exit code.
    let count = |v: Verdict| records.iter().filter(|r| r.verdict() == v).count();
    let (passed, failed) = (count(Verdict::Passed), count(Verdict::Failed));
    let (reported, missing) = (count(Verdict::Reported), count(Verdict::ReferenceMissing));
    let not_run = count(Verdict::NotRun);
    println!("report: {}", report.join("validation.md").display());
    if reported + missing + not_run > 0 {
        println!(
            "validation: skipped: {reported} reported without a tolerance, {missing} with the reference missing, \
             {not_run} not run in --quick"
        );
    }
    let skipped = reported + missing + not_run;
    let skipped = if skipped > 0 { format!(", {skipped} skipped") } else { String::new() };
    println!("validation: {passed} passed, {failed} failed{skipped}");
    if failed == 0 { ExitCode::SUCCESS } else { ExitCode::from(1) }
}

/// Runs every case of `names` with each of `methods` on `jobs` workers, each in a rayon pool of
/// its share of the cores, printing each run's figures as one block when it ends; the records
/// come back in the order of `names`, then `methods`. A case's methods run one after the other
/// on one worker, in order, since a later method's check compares with the earlier one's output
/// (`wc_difference_*`). The first error stops the workers from starting further cases.
fn run_cases(
    names: &[String],
    methods: &[Method],
    options: &ValidateOptions,
    jobs: usize,
) -> Result<Vec<silt_validation::Record>, (String, String)> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let quick = if options.quick { " (quick)" } else { "" };
    // Fewer cases than jobs: the cases' pools share the threads the idle jobs would have had.
    let jobs = jobs.min(names.len()).max(1);
    let threads = (rayon::current_num_threads() / jobs).max(1);
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let results: Mutex<Vec<Vec<silt_validation::Record>>> = Mutex::new(vec![Vec::new(); names.len()]);
    let failure = Mutex::new(None);
    let fail = |name: &str, message: String| {
        stop.store(true, Ordering::SeqCst);
        failure.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert((name.to_string(), message));
    };
    let worker = || {
        let pool = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
            Ok(pool) => pool,
            Err(e) => return fail("(every case)", format!("cannot start a thread pool: {e}")),
        };
        while !stop.load(Ordering::SeqCst) {
            let k = next.fetch_add(1, Ordering::SeqCst);
            let Some(name) = names.get(k) else { break };
            let mut records = Vec::new();
            for method in methods {
                if jobs == 1 {
                    eprintln!("validate: {name} [{method}]{quick}");
                }
                match pool.install(|| silt_validation::run_case_with(name, Some(*method), options)) {
                    Ok(r) => {
                        let header =
                            if jobs == 1 { String::new() } else { format!("validate: {name} [{method}]{quick}\n") };
                        eprint!("{header}{}", describe(name, &r));
                        records.push(r);
                    }
                    Err(e) => return fail(name, e.to_string()),
                }
            }
            results.lock().unwrap_or_else(|p| p.into_inner())[k] = records;
        }
    };
    if jobs == 1 {
        worker();
    } else {
        std::thread::scope(|scope| {
            for _ in 0..jobs {
                scope.spawn(worker);
            }
        });
    }
    if let Some(failure) = failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(failure);
    }
    Ok(results.into_inner().unwrap_or_else(|p| p.into_inner()).into_iter().flatten().collect())
}

/// A finished case's metrics against their tolerances and targets, and its verdict, a line each.
fn describe(name: &str, r: &silt_validation::Record) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    for (metric, value) in &r.metrics {
        let tol = match (r.tolerances.get(metric), r.targets.get(metric)) {
            (Some(t), Some(target)) => format!(" (tolerance {t}; {})", target.describe(*value)),
            (Some(t), None) => format!(" (tolerance {t})"),
            (None, Some(t)) => format!(" ({})", t.describe(*value)),
            (None, None) => String::new(),
        };
        let _ = writeln!(out, "  {metric:<36} {value:>10.4}{tol}");
    }
    if let (Some(target), false) = (r.targets.get("observed_order"), r.resolution.is_empty()) {
        let order = r.observed_order();
        let _ = writeln!(out, "  {:<36} {order:>10.4} ({})", "observed_order", target.describe(order));
    }
    if let (Status::NotRun, Some(note)) = (r.status, &r.note) {
        let _ = writeln!(out, "  {note}");
    }
    let verdict = if r.status == Status::Diverged { "DIVERGED".to_string() } else { r.verdict().to_string() };
    let _ = writeln!(out, "  {name} [{}] {verdict} in {:.1} s", r.method, r.wall_seconds);
    out
}

fn stability(quick: bool, report: PathBuf, only: Vec<String>) -> ExitCode {
    let options = silt_validation::stability::StabilityOptions {
        root: workspace_root(),
        quick,
        report_dir: report.clone(),
        progress: true,
        only,
    };
    let runs = match silt_validation::stability::run_stability(&options) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = silt_validation::stability::write_stability_report(&report, &runs) {
        eprintln!("error: cannot write the report in {}: {e}", report.display());
        return ExitCode::from(2);
    }
    use silt_validation::stability::StabilityClass as C;
    let count = |c: C| runs.iter().filter(|r| r.outcome.class == c).count();
    println!("report: {}", report.join("stability.md").display());
    println!(
        "stability: {} runs: {} stable, {} noisy, {} diverged",
        runs.len(),
        count(C::Stable),
        count(C::Noisy),
        count(C::Diverged)
    );
    ExitCode::SUCCESS
}

/// Reads criterion's estimate (median) for every benchmark that reported a throughput.
fn print_throughputs(root: &Path, filter: Option<&str>) {
    let dir = root.join("target").join("criterion");
    let mut rows = Vec::new();
    let mut stack = vec![dir];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                if p.file_name().is_some_and(|n| n == "new") {
                    let bench = p.join("benchmark.json");
                    let est = p.join("estimates.json");
                    let (Ok(b), Ok(s)) = (std::fs::read_to_string(&bench), std::fs::read_to_string(&est)) else {
                        continue;
                    };
                    let (Ok(b), Ok(s)) =
                        (serde_json::from_str::<serde_json::Value>(&b), serde_json::from_str::<serde_json::Value>(&s))
                    else {
                        continue;
                    };
                    let id = b["full_id"].as_str().unwrap_or("?").to_string();
                    if filter.is_some_and(|f| !id.contains(f)) {
                        continue;
                    }
                    let median_ns = s["median"]["point_estimate"].as_f64().unwrap_or(f64::NAN);
                    let elements = b["throughput"]["Elements"].as_f64();
                    rows.push((id, median_ns, elements));
                } else {
                    stack.push(p);
                }
            }
        }
    }
    rows.sort_by(|a, b| a.0.cmp(&b.0));
    println!("\n{:<44} {:>14} {:>22}", "benchmark", "median", "particle-steps/s");
    for (id, ns, elements) in rows {
        let rate = elements.map(|n| format!("{:.3e}", n / (ns * 1e-9))).unwrap_or_else(|| "-".into());
        println!("{id:<44} {:>11.3} ms {rate:>22}", ns * 1e-6);
    }
}

fn bench(filter: Option<String>) -> ExitCode {
    let root = workspace_root();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(&root).args(["bench", "-p", "silt-benches"]);
    if let Some(f) = &filter {
        cmd.args(["--", f.as_str()]);
    }
    match cmd.status() {
        Ok(s) if s.success() => {
            print_throughputs(&root, filter.as_deref());
            ExitCode::SUCCESS
        }
        Ok(s) => {
            eprintln!("error: cargo bench failed ({s})");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("error: cannot run cargo: {e}");
            ExitCode::from(1)
        }
    }
}

/// The median [ns] criterion last measured for `group/id`.
fn criterion_median(root: &Path, group: &str, id: &str) -> Option<f64> {
    let path = root.join("target").join("criterion").join(group).join(id).join("new").join("estimates.json");
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["median"]["point_estimate"].as_f64()
}

/// One side of an alternating comparison: criterion's `--bench bench` run for the benchmark
/// `group/id`, with extra cargo arguments.
struct Side<'a> {
    id: &'a str,
    cargo_args: &'a [&'a str],
}

/// Rayon threads of an alternating comparison: `None` leaves the bench's default pool.
type Threads = Option<usize>;

/// Runs the two sides of a comparison alternately, `rounds` times each, so that a change of
/// machine load hits both alike, and gives each side's criterion medians [ns], round by round.
fn alternate(
    bench: &str,
    group: &str,
    sides: [Side; 2],
    rounds: usize,
    threads: Threads,
) -> Result<[Vec<f64>; 2], String> {
    let root = workspace_root();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut medians = [Vec::new(), Vec::new()];
    for round in 0..2 * rounds {
        let side = &sides[round % 2];
        let mut cmd = Command::new(&cargo);
        cmd.current_dir(&root).args(["bench", "-p", "silt-benches", "--bench", bench]).args(side.cargo_args);
        if let Some(t) = threads {
            cmd.env("RAYON_NUM_THREADS", t.to_string());
        }
        // Criterion's filter: only this side's benchmark (a regular expression, anchored).
        cmd.args(["--", &format!("^{group}/{}$", side.id)]);
        match cmd.status() {
            Ok(s) if s.success() => {}
            other => return Err(format!("cargo bench failed: {other:?}")),
        }
        let median = criterion_median(&root, group, side.id)
            .ok_or_else(|| format!("no criterion estimate for {group}/{}", side.id))?;
        medians[round % 2].push(median);
    }
    Ok(medians)
}

/// The median of a few figures (the scaling report's own).
fn median_of(v: &[f64]) -> f64 {
    scaling::median(v.to_vec())
}

/// Round-by-round medians in ms, for the printout.
fn in_ms(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| (x * 1e-3).round() / 1e3).collect()
}

fn modules_overhead() -> ExitCode {
    let sides = [
        Side { id: "dam_break_20k_compiled_out", cargo_args: &["--no-default-features"] },
        Side { id: "dam_break_20k_compiled_in", cargo_args: &[] },
    ];
    let [without, with] = match alternate("modules", "modules_overhead", sides, 4, None) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let ratio = median_of(&with) / median_of(&without);
    println!(
        "modules overhead: step {:.3} ms with the modules compiled in, {:.3} ms compiled out (medians {:?} / {:?} ms): ratio {ratio:.3} (target ≤ 1.05)",
        median_of(&with) * 1e-6,
        median_of(&without) * 1e-6,
        in_ms(&with),
        in_ms(&without)
    );
    ExitCode::SUCCESS
}

/// What particle shifting adds to a WC step (issue 14's cost target): the consistency bench's
/// 10k dam-break step without and with it, alternately, seven times each, on one thread (the
/// cost per core, and less exposed to the other core's load). The share is the median over the
/// rounds of each round's shifting median over the plain median just before it: a pair measured
/// a few seconds apart sees the same machine, where the medians over all rounds mix loads.
fn consistency_share() -> ExitCode {
    let sides =
        [Side { id: "dam_break_10k_plain", cargo_args: &[] }, Side { id: "dam_break_10k_shifting", cargo_args: &[] }];
    let [plain, shifting] = match alternate("consistency", "consistency_step", sides, 7, Some(1)) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let ratios: Vec<f64> = shifting.iter().zip(&plain).map(|(s, p)| s / p).collect();
    let share = median_of(&ratios) - 1.0;
    println!(
        "shifting's share of a WC step, one thread: +{:.1} % (median of the rounds' ratios {:?}; target ≤ 30 %); step medians with it {:?} ms, without {:?} ms",
        100.0 * share,
        ratios.iter().map(|r| (r * 1e3).round() / 1e3).collect::<Vec<_>>(),
        in_ms(&shifting),
        in_ms(&plain),
    );
    ExitCode::SUCCESS
}

/// The dam break at l0 = 0.01 m (20,000 fluid particles) under each method, timed whole, with its
/// front and column-height errors against Martin & Moyce: cost and accuracy of the same run.
fn end_to_end(sim_time: f64) -> ExitCode {
    let root = workspace_root();
    let report = root.join("target").join("end_to_end");
    let options = ValidateOptions {
        root: root.clone(),
        quick: false,
        report_dir: report.clone(),
        progress: true,
        particle_spacing: Some(0.01),
        bless: false,
    };
    let mut rows = Vec::new();
    for method in Method::ALL {
        eprintln!("end-to-end: dam_break [{method}], l0 = 0.01 m, {sim_time} s simulated");
        match silt_validation::run_case_until("dam_break", Some(method), Some(sim_time), &options) {
            Ok(r) => rows.push(r),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    if let Err(e) = silt_validation::write_reports(&report, &rows) {
        eprintln!("error: cannot write the report in {}: {e}", report.display());
    }
    println!(
        "\n{:<6} {:>7} {:>7} {:>9} {:>10} {:>11} {:>12} {:>10}",
        "method", "fluid", "steps", "wall [s]", "status", "wall s per", "front error", "height err"
    );
    println!(
        "{:<6} {:>7} {:>7} {:>9} {:>10} {:>11} {:>12} {:>10}",
        "", "", "", "", "", "sim. s", "(mean rel)", "(mean rel)"
    );
    for r in &rows {
        let per = if r.simulated_time > 0.0 { r.wall_seconds / r.simulated_time } else { f64::NAN };
        let metric = |name: &str| r.metrics.get(name).copied().unwrap_or(f64::NAN);
        println!(
            "{:<6} {:>7} {:>7} {:>9.1} {:>10} {per:>11.1} {:>12.4} {:>10.4}",
            r.method,
            r.n_fluid,
            r.n_steps,
            r.wall_seconds,
            format!("{:?}", r.status),
            metric("front_mean_rel_error"),
            metric("column_height_mean_rel_error"),
        );
    }
    println!("report: {}", report.join("validation.md").display());
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    // As in the CLI: faer sequential, rayon for the particle loops.
    faer::set_global_parallelism(faer::Par::Seq);
    match Cli::parse().command {
        Task::Validate { quick, full: _, case, report, method, bless, jobs } => {
            validate(quick, case, report, method, bless, jobs)
        }
        Task::Stability { quick, report, sweep } => stability(quick, report, sweep),
        Task::Bench { modules: true, .. } => modules_overhead(),
        Task::Bench { consistency: true, .. } => consistency_share(),
        Task::Bench { peers: true, sim_time, spacing, method, .. } => {
            peers::run(&workspace_root(), sim_time, spacing, method)
        }
        Task::Bench { scaling: true, size, threads, .. } => scaling::run(&workspace_root(), size, threads),
        Task::Bench { split: true, .. } => split::run(&workspace_root()),
        Task::Bench { end_to_end: true, sim_time, .. } => end_to_end(sim_time),
        Task::Bench { filter: Some(f), .. } => bench(Some(f)),
        Task::Bench { sim_time, .. } => match bench(None) {
            ExitCode::SUCCESS => end_to_end(sim_time),
            failed => failed,
        },
    }
}
