//! `silt`: run and check scenes.
//!
//! Exit codes: 0 done, 1 output could not be written, 2 bad input, 3 diverged, 4 interrupted
//! (Ctrl-C or SIGTERM; a checkpoint was written and `silt run --resume DIR` continues).

use clap::{Parser, Subcommand};
use silt_pressure::Method;
use silt_runner::{RunOptions, RunStatus};
use silt_validation::AccuracyEntry;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Mesh-free two-phase MPS simulation of water and sediment.
#[derive(Parser)]
#[command(name = "silt", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene: VTK frames with a .pvd series, diagnostics.csv, summary.json and a restart
    /// checkpoint in --out. Ctrl-C or SIGTERM stops with a checkpoint; --resume continues.
    Run {
        /// Scene file (RON), e.g. cases/dam_break.ron (not with --resume).
        #[arg(required_unless_present = "resume", conflicts_with = "resume")]
        scene: Option<PathBuf>,
        /// Continue the run whose output directory (with its checkpoint.bin) is DIR; output goes
        /// on in DIR. Only --end-time, --max-steps, --no-frames and --quiet may be given with it.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "spacing", "pressure"])]
        resume: Option<PathBuf>,
        /// Output directory (default out/<scene name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the particle spacing [m].
        #[arg(long)]
        spacing: Option<f64>,
        /// Override the end time [s].
        #[arg(long)]
        end_time: Option<f64>,
        /// Override the pressure method: `wc` (weakly compressible) or `ppe` (semi-implicit).
        #[arg(long, value_enum)]
        pressure: Option<Method>,
        /// Stop after this many steps.
        #[arg(long)]
        max_steps: Option<u64>,
        /// Do not write VTK frames.
        #[arg(long)]
        no_frames: bool,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Validate a scene and print the derived quantities without running it.
    Check {
        /// Scene file (RON).
        scene: PathBuf,
        /// Override the particle spacing [m].
        #[arg(long)]
        spacing: Option<f64>,
        /// Override the pressure method: `wc` or `ppe`.
        #[arg(long, value_enum)]
        pressure: Option<Method>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

const EXIT_OUTPUT: u8 = 1;
const EXIT_BAD_INPUT: u8 = 2;
const EXIT_DIVERGED: u8 = 3;
const EXIT_INTERRUPTED: u8 = 4;

fn load(
    path: &std::path::Path,
    spacing: Option<f64>,
    end_time: Option<f64>,
    pressure: Option<Method>,
) -> Result<silt_scene::Scene, ExitCode> {
    let mut scene = silt_scene::load(path).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(EXIT_BAD_INPUT)
    })?;
    if let Some(s) = spacing {
        scene = scene.with_particle_spacing(s);
    }
    if let Some(t) = end_time {
        scene.end_time = t;
    }
    if let Some(method) = pressure {
        scene = scene.with_pressure_method(method).map_err(|e| {
            eprintln!("error: --pressure {method}: {}", e.message);
            ExitCode::from(EXIT_BAD_INPUT)
        })?;
    }
    if spacing.is_some() || end_time.is_some() {
        // Overrides come from the command line: report them as such.
        scene.validate().map_err(|e| {
            eprintln!("error: command-line override: field `{}`: {}", e.field, e.message);
            ExitCode::from(EXIT_BAD_INPUT)
        })?;
    }
    Ok(scene)
}

/// The processes of a run started by `mpirun` (a build with the feature `mpi`), `None` for a
/// run on one. A build without MPI started by a launcher on several processes is refused:
/// each would run the whole scene into the same directory.
#[cfg(feature = "mpi")]
fn processes() -> Result<Option<Box<dyn silt_parallel::Processes + Send>>, ExitCode> {
    use silt_parallel::Processes as _;
    match silt_mpi::World::initialize() {
        Some(world) if world.size() > 1 => Ok(Some(Box::new(world))),
        Some(_) => Ok(None),
        None if launched_processes() > 1 => {
            // Each process would otherwise run the whole scene into the same directory.
            eprintln!(
                "error: started on {} processes, but MPI could not be initialised with threads \
                 (MPI_THREAD_SERIALIZED): use an MPI library built with thread support",
                launched_processes()
            );
            Err(ExitCode::from(EXIT_BAD_INPUT))
        }
        None => Ok(None),
    }
}

/// The process count a launcher says this process is one of (Open MPI's `mpirun`, or a PMI
/// launcher such as `srun`), 1 when started alone.
fn launched_processes() -> usize {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"]
        .iter()
        .filter_map(|var| std::env::var(var).ok()?.parse::<usize>().ok())
        .max()
        .unwrap_or(1)
}

#[cfg(not(feature = "mpi"))]
fn processes() -> Result<Option<Box<dyn silt_parallel::Processes + Send>>, ExitCode> {
    let launched = launched_processes();
    if launched > 1 {
        eprintln!(
            "error: started on {launched} processes, but this silt was built without MPI: build it with \
             `cargo build --release --features mpi` (see README, \"Runs over several processes\"), or run one process"
        );
        return Err(ExitCode::from(EXIT_BAD_INPUT));
    }
    Ok(None)
}

/// Several processes on one machine share its cores: unless `RAYON_NUM_THREADS` says
/// otherwise, each takes its share (the processes on this node, from Open MPI's
/// `OMPI_COMM_WORLD_LOCAL_SIZE`), rather than all of them each, which oversubscribes the
/// cores and slows every step.
fn share_cores(split: bool) {
    if !split || std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    let local: usize = std::env::var("OMPI_COMM_WORLD_LOCAL_SIZE").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / local.max(1)).max(1);
    // Fails only if the pool was built already, and then it stays as it is.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(threads).build_global();
}

/// Splits `sim` over `processes` when there are several (see `Simulation::split_over`).
fn split(
    sim: silt_coupling::Simulation,
    processes: Option<Box<dyn silt_parallel::Processes + Send>>,
) -> Result<silt_coupling::Simulation, ExitCode> {
    let Some(processes) = processes else { return Ok(sim) };
    let (rank, size) = (processes.rank(), processes.size());
    sim.split_over(processes).map_err(|e| {
        if rank == 0 {
            eprintln!("error: mpirun -n {size}: {e}");
        }
        ExitCode::from(EXIT_BAD_INPUT)
    })
}

fn build(scene: &silt_scene::Scene, path: &std::path::Path) -> Result<silt_scene::Built, ExitCode> {
    scene.build().map_err(|e| {
        let source = std::fs::read_to_string(path).unwrap_or_default();
        eprintln!("error: {}", e.locate(path, &source));
        ExitCode::from(EXIT_BAD_INPUT)
    })
}

/// The accuracy summary of the validation cases, `validation/accuracy_cost.json` in the
/// workspace that holds the scene (or the current directory's).
fn accuracy_summary(scene_path: &std::path::Path) -> Option<Vec<AccuracyEntry>> {
    let start = std::fs::canonicalize(scene_path).ok().and_then(|p| p.parent().map(|d| d.to_path_buf()));
    let cwd = std::env::current_dir().ok();
    for dir in start.iter().chain(cwd.iter()) {
        for ancestor in dir.ancestors() {
            let file = ancestor.join("validation").join(silt_validation::ACCURACY_FILE);
            if let Ok(text) = std::fs::read_to_string(&file) {
                return serde_json::from_str(&text).ok();
            }
        }
    }
    None
}

/// From the validation cases' accuracy–cost data, the coarsest spacing that met the tolerance on
/// the validated case most like `scene` (same rheologies, then same pressure method), in
/// spacings per that case's length scale.
fn suggest_spacing(scene_path: &std::path::Path, scene: &silt_scene::Scene) -> Option<String> {
    let Some(entries) = accuracy_summary(scene_path) else {
        return Some("no accuracy–cost data (validation/accuracy_cost.json) found".into());
    };
    let mut ours: Vec<&str> = scene
        .fluids
        .iter()
        .filter(|f| scene.regions.iter().any(|r| r.fluid == f.name))
        .map(|f| f.rheology.name())
        .collect();
    ours.sort();
    ours.dedup();
    let method = scene.method();
    let score = |e: &AccuracyEntry| -> i32 {
        let theirs: Vec<&str> = e.rheologies.iter().map(String::as_str).collect();
        let rheology = if theirs == ours {
            4
        } else if theirs.iter().any(|t| ours.contains(t)) {
            2
        } else {
            0
        };
        // The scene's own validation case first (if it still has the case's rheologies), then
        // the same rheologies, then the same method.
        8 * i32::from(rheology == 4 && e.case == scene.name) + rheology + i32::from(e.method == method)
    };
    let best = entries
        .iter()
        .filter(|e| e.tolerance.is_some() && e.length_scale.is_some())
        .filter(|e| score(e) >= 2)
        .max_by_key(|e| score(e))?;
    let (case, metric) = (&best.case, &best.metric);
    let (tolerance, length) = (best.tolerance?, best.length_scale?);
    // A point with a value the summary could not write (null, read as NaN) is not one.
    let points: Vec<(f64, f64, f64)> =
        best.points.iter().copied().filter(|p| !(p.0.is_nan() || p.1.is_nan() || p.2.is_nan())).collect();
    let met = points.iter().filter(|p| p.1 <= tolerance).max_by(|a, b| a.0.total_cmp(&b.0));
    let about = format!("the validated case `{case}` ({}, {})", best.method, best.rheologies.join(" + "));
    Some(match met {
        Some(&(h, error, cost)) => format!(
            "{about} met {metric} ≤ {tolerance} at l0 = {h} m, the coarsest of its spacings that did ({error:.3}; \
             {cost:.2} s per simulated s): {:.0} spacings across its length scale {length} m; use at least as many \
             across yours (this scene: l0 = {} m)",
            length / h,
            scene.particle_spacing
        ),
        None => format!("{about} did not meet {metric} ≤ {tolerance} at any spacing tried; see its validation record"),
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // faer's own threads are not faster on small machines (CRATES.md); rayon runs the particle
    // loops instead.
    faer::set_global_parallelism(faer::Par::Seq);
    match cli.command {
        Command::Check { scene: path, spacing, pressure, json } => {
            let scene = match load(&path, spacing, None, pressure) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let built = match build(&scene, &path) {
                Ok(b) => b,
                Err(code) => return code,
            };
            let d = &built.derived;
            if json {
                println!("{}", serde_json::to_string_pretty(d).unwrap_or_default());
            } else {
                println!("scene            {} ({})", scene.name, path.display());
                println!("pressure         {}", scene.method());
                println!("particles        {} fluid, {} wall, {} dummy", d.n_fluid, d.n_wall, d.n_dummy);
                println!("spacing l0       {:.6} m", d.particle_spacing);
                println!(
                    "influence r_e    {:.6} m ({:.3} l0)",
                    d.influence_radius,
                    d.influence_radius / d.particle_spacing
                );
                println!("n0               {:.6}", d.n0);
                println!(
                    "lambda           {:.6e} m^2 ({:.6} l0^2)",
                    d.lambda,
                    d.lambda / (d.particle_spacing * d.particle_spacing)
                );
                if let Some(c0) = d.sound_speed {
                    println!("sound speed c0   {c0:.3} m/s");
                }
                println!(
                    "first dt         {:.3e} s (about {:.0} steps to t = {} s)",
                    d.dt_estimate, d.n_steps_estimate, scene.end_time
                );
                println!(
                    "memory           {:.1} MiB ({:.0} bytes per particle)",
                    d.memory_bytes as f64 / (1024.0 * 1024.0),
                    d.memory_bytes_per_particle
                );
                println!("modules          {}", d.modules.join(", "));
                if let Some(line) = suggest_spacing(&path, &scene) {
                    println!("spacing advice   {line}");
                }
                for w in &d.warnings {
                    println!("warning: {w}");
                }
                println!("scene is valid");
            }
            ExitCode::SUCCESS
        }
        Command::Run { scene, resume, out, spacing, end_time, pressure, max_steps, no_frames, quiet } => {
            let processes = match processes() {
                Ok(p) => p,
                Err(code) => return code,
            };
            // On several processes the first speaks for the run.
            let rank = processes.as_ref().map_or(0, |p| p.rank());
            let n_processes = processes.as_ref().map_or(1, |p| p.size());
            share_cores(n_processes > 1);
            let quiet = quiet || rank != 0;
            let interrupt = Arc::new(AtomicBool::new(false));
            {
                let flag = interrupt.clone();
                // Without a handler Ctrl-C still ends the run, only without a checkpoint.
                // A second Ctrl-C ends at once, for a step that takes too long.
                let handler = move || {
                    if flag.swap(true, Ordering::Relaxed) {
                        std::process::exit(130);
                    }
                };
                if let Err(e) = ctrlc::set_handler(handler) {
                    eprintln!("warning: Ctrl-C will not write a checkpoint: {e}");
                }
            }
            let options = |out_dir: PathBuf| RunOptions {
                progress: !quiet,
                max_steps,
                write_frames: !no_frames,
                interrupt: Some(interrupt.clone()),
                ..RunOptions::new(out_dir)
            };
            let (outcome, out_dir) = if let Some(dir) = resume {
                let mut checkpoint = match silt_runner::checkpoint::read(&dir) {
                    Ok(c) => c,
                    Err(e) => {
                        eprintln!("error: --resume {}: {e}", dir.display());
                        return ExitCode::from(EXIT_BAD_INPUT);
                    }
                };
                if let Some(t) = end_time {
                    checkpoint.scene.end_time = t;
                    if let Err(e) = checkpoint.scene.validate() {
                        eprintln!("error: command-line override: field `{}`: {}", e.field, e.message);
                        return ExitCode::from(EXIT_BAD_INPUT);
                    }
                }
                let path = checkpoint.scene_file.clone();
                let mut built = match build(&checkpoint.scene, &path) {
                    Ok(b) => b,
                    Err(code) => return code,
                };
                if let Err(e) = built.simulation.restore(checkpoint.state.clone()) {
                    eprintln!("error: --resume {}: {e}", dir.display());
                    return ExitCode::from(EXIT_BAD_INPUT);
                }
                let simulation = match split(built.simulation, processes) {
                    Ok(s) => s,
                    Err(code) => return code,
                };
                if !quiet {
                    eprintln!(
                        "silt: resuming {} with {} at t = {:.6} s (step {}), to t = {} s, output in {}",
                        checkpoint.scene.name,
                        checkpoint.scene.method(),
                        checkpoint.state.time,
                        checkpoint.state.step,
                        checkpoint.scene.end_time,
                        dir.display()
                    );
                }
                (silt_runner::resume(checkpoint, simulation, built.derived, &options(dir.clone())), dir)
            } else {
                let Some(path) = scene else { return ExitCode::from(EXIT_BAD_INPUT) };
                let scene = match load(&path, spacing, end_time, pressure) {
                    Ok(s) => s,
                    Err(code) => return code,
                };
                let built = match build(&scene, &path) {
                    Ok(b) => b,
                    Err(code) => return code,
                };
                let out_dir = out.unwrap_or_else(|| PathBuf::from("out").join(&scene.name));
                if !quiet {
                    let d = &built.derived;
                    let over = if n_processes > 1 { format!(" on {n_processes} processes") } else { String::new() };
                    eprintln!(
                        "silt: {} with {} ({} fluid + {} boundary particles){over}, to t = {} s, output in {}",
                        scene.name,
                        scene.method(),
                        d.n_fluid,
                        d.n_wall + d.n_dummy,
                        scene.end_time,
                        out_dir.display()
                    );
                }
                let simulation = match split(built.simulation, processes) {
                    Ok(s) => s,
                    Err(code) => return code,
                };
                (silt_runner::run(&scene, &path, simulation, built.derived, &options(out_dir.clone())), out_dir)
            };
            match outcome {
                Ok(outcome) => {
                    let s = &outcome.summary;
                    match s.status {
                        RunStatus::Done => {
                            if !quiet {
                                eprintln!(
                                    "silt: done: {} steps in {:.1} s ({:.2e} particle-steps/s), {} frames in {}",
                                    s.n_steps,
                                    s.wall_seconds,
                                    s.particle_steps_per_second,
                                    s.n_frames,
                                    out_dir.display()
                                );
                            }
                            ExitCode::SUCCESS
                        }
                        RunStatus::Interrupted if rank != 0 => ExitCode::from(EXIT_INTERRUPTED),
                        RunStatus::Interrupted => {
                            eprintln!(
                                "silt: interrupted at t = {:.6} s (step {}); checkpoint written: continue with\n      silt run --resume {}",
                                s.simulated_time,
                                s.n_steps,
                                out_dir.display()
                            );
                            ExitCode::from(EXIT_INTERRUPTED)
                        }
                        RunStatus::Diverged if rank != 0 => ExitCode::from(EXIT_DIVERGED),
                        RunStatus::Diverged => {
                            if let Some(d) = &s.diagnosis {
                                eprintln!("error: {d}");
                                if let (Some(id), Some(x)) = (d.particle, d.position) {
                                    eprintln!("       worst particle: id {} at ({:.4}, {:.4}) m", id.0, x.0, x.1);
                                }
                            }
                            eprintln!(
                                "       kept {} frames; the last good state (t = {:.6} s) is in {} and in its checkpoint",
                                s.n_frames,
                                s.simulated_time,
                                out_dir.join("last_good.vtu").display()
                            );
                            ExitCode::from(EXIT_DIVERGED)
                        }
                    }
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(EXIT_OUTPUT)
                }
            }
        }
    }
}
