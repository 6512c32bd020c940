//! Runs a simulation to its end time with output.
//!
//! Owns what a run leaves on disk: VTK frames (`frame_NNNNN.vtu`) and their `.pvd` series,
//! `diagnostics.csv`, `summary.json`, restart checkpoints (`checkpoint.bin`, see [`checkpoint`]),
//! and on divergence `last_good.vtu` plus the diagnosis. It drives [`silt_coupling::Simulation::step`] and never changes the physics.

#![warn(missing_docs)]

pub mod bed;
pub mod checkpoint;
pub mod profiles;
pub mod velocity_profile;
pub mod vtk;

pub use bed::BedProfile;
pub use checkpoint::{Checkpoint, CheckpointError, RunnerState};
pub use profiles::SurfaceProfiles;
pub use velocity_profile::VelocityProfile;

use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use silt_coupling::{Divergence, Probe, Simulation};
use silt_math::Real;
use silt_pressure::Method;
use silt_scene::{DerivedQuantities, Scene};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// How to run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Output directory (created if missing).
    pub out_dir: PathBuf,
    /// Show a progress bar on standard error (hidden anyway when it is not a terminal).
    pub progress: bool,
    /// Stop after this many steps (smoke tests), if set.
    pub max_steps: Option<u64>,
    /// Write VTK frames (validation runs may skip them).
    pub write_frames: bool,
    /// Write restart checkpoints (at the scene's cadence and at every stop).
    pub checkpoints: bool,
    /// When this becomes true (Ctrl-C, SIGTERM), the run stops after the current step, writes a
    /// checkpoint and returns [`RunStatus::Interrupted`].
    pub interrupt: Option<Arc<AtomicBool>>,
}

impl RunOptions {
    /// Options for a run writing into `out_dir`: frames and checkpoints on, no progress bar.
    pub fn new(out_dir: impl Into<PathBuf>) -> Self {
        RunOptions {
            out_dir: out_dir.into(),
            progress: false,
            max_steps: None,
            write_frames: true,
            checkpoints: true,
            interrupt: None,
        }
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStatus {
    /// Reached the end time (or the step limit).
    Done,
    /// Stopped by a health check; the diagnosis is in `diagnosis`.
    Diverged,
    /// Stopped on request (Ctrl-C, SIGTERM); `silt run --resume` continues it.
    Interrupted,
}

/// What `summary.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// Scene name.
    pub scene: String,
    /// Scene file.
    pub scene_file: String,
    /// Pressure method (`wc`, `ppe`).
    pub pressure_method: Method,
    /// Particles at the end (all kinds).
    pub n_particles: usize,
    /// Fluid particles at the end.
    pub n_fluid: usize,
    /// Processes the run was split over (1 for a run on one).
    pub n_processes: usize,
    /// Particles each process held at the end (its slab's; one entry on one process).
    pub particles_per_process: Vec<usize>,
    /// Halo copies each process held at the end, beside its own (all 0 on one process): the
    /// work a split run does twice.
    pub halo_copies_per_process: Vec<usize>,
    /// On a split run, the first process's seconds in its exchanges (halo refreshes,
    /// repartitions, the solves' refreshes, reductions, output gathers); `None` on one process.
    pub split_timing: Option<silt_coupling::SplitTiming>,
    /// Fluid particles that left through the open sides of the domain (no wall there) and were
    /// removed.
    pub fluid_lost: u64,
    /// Steps of this run segment (since it started or was resumed) that were taken again with
    /// a halved time step before they passed (`health.max_step_halvings`).
    pub steps_halved: u64,
    /// Steps taken.
    pub n_steps: u64,
    /// Wall-clock time of the stepping loop, output included [s].
    pub wall_seconds: f64,
    /// End time asked for [s].
    pub end_time: f64,
    /// Simulated time reached [s].
    pub simulated_time: f64,
    /// Mean time step [s].
    pub mean_dt: f64,
    /// Smallest time step [s].
    pub min_dt: f64,
    /// Particle-steps per wall second.
    pub particle_steps_per_second: f64,
    /// Frames written.
    pub n_frames: usize,
    /// Heap held per particle at the end of the run [bytes]: the state, the last good columns, the
    /// neighbour structures, the step's scratch and the pressure solver's caches, as they have
    /// grown (`derived.memory_bytes_per_particle` is the estimate at set-up, before any step).
    pub memory_bytes_per_particle_at_end: f64,
    /// Done or diverged.
    pub status: RunStatus,
    /// The diagnosis of a diverged run.
    pub diagnosis: Option<Divergence>,
    /// Derived quantities of the scene.
    pub derived: DerivedQuantities,
    /// The restart checkpoint written at the stop, if any.
    pub checkpoint: Option<String>,
    /// Simulated time this segment of the run started from [s]: 0, or the checkpoint's time
    /// when resumed.
    pub started_at_time: f64,
}

impl RunSummary {
    /// What a process of a split run that does not write returns: its own figures, without
    /// the whole domain's (which the first process gathers and writes).
    fn of_follower(
        (scene, scene_file): (&Scene, &Path),
        sim: &Simulation,
        derived: DerivedQuantities,
        (status, diagnosis): (RunStatus, Option<Divergence>),
        started_at_time: f64,
    ) -> Self {
        RunSummary {
            scene: scene.name.clone(),
            scene_file: scene_file.display().to_string(),
            pressure_method: sim.pressure_method(),
            n_particles: sim.particles.len(),
            n_fluid: sim.last_report().stats.n_fluid,
            n_processes: sim.split().map_or(1, |s| s.size()),
            particles_per_process: Vec::new(),
            halo_copies_per_process: Vec::new(),
            split_timing: sim.split().map(|s| s.timing()),
            fluid_lost: sim.fluid_lost(),
            steps_halved: 0,
            n_steps: sim.step,
            wall_seconds: 0.0,
            end_time: scene.end_time,
            simulated_time: sim.time,
            mean_dt: 0.0,
            min_dt: 0.0,
            particle_steps_per_second: 0.0,
            n_frames: 0,
            memory_bytes_per_particle_at_end: sim.heap_bytes() as f64 / sim.particles.len().max(1) as f64,
            status,
            diagnosis,
            derived,
            checkpoint: None,
            started_at_time,
        }
    }
}

/// Probe time series kept in memory for validation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ProbeSeries {
    /// Times of the rows [s].
    pub time: Vec<Real>,
    /// One series per probe, in scene order.
    pub values: Vec<Vec<Real>>,
    /// Kinetic energy per row [J/m].
    pub kinetic_energy: Vec<Real>,
    /// Largest fluid speed per row [m/s].
    pub max_speed: Vec<Real>,
    /// Particle count per row.
    pub n_particles: Vec<usize>,
}

/// The outcome of [`run`].
pub struct RunOutcome {
    /// What went into `summary.json`.
    pub summary: RunSummary,
    /// Probe series.
    pub series: ProbeSeries,
    /// The simulation in its final (or last good) state.
    pub simulation: Simulation,
    /// The surface profiles written at the scene's `output.profiles` times.
    pub profiles: Vec<SurfaceProfiles>,
    /// The bed profiles of the scene's `output.bed`, from the start of the run (also the part
    /// before a checkpoint this segment resumed from).
    pub bed: Vec<BedProfile>,
    /// The velocity profiles of the scene's `output.velocity_profiles`, from the start of the
    /// run (also the part before a checkpoint this segment resumed from).
    pub velocity_profiles: Vec<VelocityProfile>,
}

/// Output that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct OutputError {
    /// The file or directory.
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

/// Writes `chart` as `<stem>.png` and `<stem>.svg` into `dir`, `size` pixels.
pub(crate) fn write_chart(
    chart: &silt_plot::Chart,
    dir: &Path,
    stem: &str,
    size: (u32, u32),
) -> Result<(), OutputError> {
    for (ext, png) in [("png", true), ("svg", false)] {
        let path = dir.join(format!("{stem}.{ext}"));
        let drawn =
            if png { silt_plot::write_png(chart, &path, size) } else { silt_plot::write_svg(chart, &path, size) };
        drawn.map_err(|e| OutputError { path: path.clone(), source: std::io::Error::other(e.to_string()) })?;
    }
    Ok(())
}

/// Appends `text` to the existing file `path` (a CSV the run adds rows to as it samples).
fn append(path: &Path, text: &str) -> Result<(), OutputError> {
    use std::io::Write as _;
    let mut f = std::fs::OpenOptions::new().append(true).open(path).map_err(io_err(path))?;
    f.write_all(text.as_bytes()).map_err(io_err(path))
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError { path: path.to_path_buf(), source }
}

struct Writer<'a> {
    scene: &'a Scene,
    out_dir: &'a Path,
    frames: Vec<(Real, String)>,
    /// The open `diagnostics.csv`; `None` on the processes of a split run that do not write.
    diagnostics: Option<csv::Writer<std::fs::File>>,
    probes: &'a [Probe],
    series: ProbeSeries,
    write_frames: bool,
}

impl Writer<'_> {
    /// A frame of the whole domain, its particles in id order (so that a split run's frames are
    /// those of one process). On a split run a collective call; only the first process writes.
    fn frame(&mut self, sim: &mut Simulation, name: String) -> Result<(), OutputError> {
        if !self.write_frames {
            return Ok(());
        }
        let time = sim.time;
        let Some(all) = sim.gather_particles() else {
            self.frames.push((time, name));
            return Ok(());
        };
        let path = self.out_dir.join(&name);
        let o = &self.scene.output;
        vtk::write_vtu(&path, &all, &o.fields, sim.reference().n0, o.boundary_particles).map_err(io_err(&path))?;
        self.frames.push((time, name));
        let pvd = self.out_dir.join(format!("{}.pvd", self.scene.name));
        vtk::write_pvd(&pvd, &self.frames).map_err(io_err(&pvd))
    }

    /// A row of `diagnostics.csv` and the probes' values, of the whole domain (a collective
    /// call on a split run; only the first process writes).
    fn row(&mut self, sim: &mut Simulation) -> Result<(), OutputError> {
        match on_whole(sim, |whole| self.row_of(whole)) {
            Some(written) => written,
            None => {
                self.series.time.push(sim.time);
                Ok(())
            }
        }
    }

    fn row_of(&mut self, sim: &Simulation) -> Result<(), OutputError> {
        let r = sim.last_report();
        let s = &r.stats;
        let mut record = vec![
            format!("{:.9e}", sim.time),
            format!("{:.6e}", r.dt),
            sim.particles.len().to_string(),
            s.n_fluid.to_string(),
            format!("{:.9e}", s.kinetic_energy),
            format!("{:.6e}", s.max_speed),
            format!("{:.9}", s.mean_density_ratio),
            format!("{:.9}", s.max_density_ratio),
            r.pressure.iterations.to_string(),
            format!("{:.3e}", r.pressure.relative_residual),
            r.pressure.n_free_surface.to_string(),
            format!("{:.3e}", r.max_shift),
            format!("{:.3e}", r.mean_shift),
            (sim.fluid_lost() + s.n_leaving as u64).to_string(),
        ];
        self.series.time.push(sim.time);
        self.series.kinetic_energy.push(s.kinetic_energy);
        self.series.max_speed.push(s.max_speed);
        self.series.n_particles.push(sim.particles.len());
        for (k, probe) in self.probes.iter().enumerate() {
            let v = probe.evaluate(sim);
            self.series.values[k].push(v);
            record.push(format!("{v:.9e}"));
        }
        let path = self.out_dir.join("diagnostics.csv");
        match &mut self.diagnostics {
            Some(d) => d.write_record(&record).map_err(|e| io_err(&path)(e.into())),
            None => Ok(()),
        }
    }

    fn flush(&mut self, path: &Path) -> Result<(), OutputError> {
        match &mut self.diagnostics {
            Some(d) => d.flush().map_err(io_err(path)),
            None => Ok(()),
        }
    }
}

/// `f` on the whole domain: on a split run a collective call in which every process sends its
/// slab's particles to the first, which runs `f` with them in place of its own (the others get
/// `None`); on one process `f` on the simulation as it is.
fn on_whole<R>(sim: &mut Simulation, f: impl FnOnce(&Simulation) -> R) -> Option<R> {
    if sim.split().is_none() {
        return Some(f(sim));
    }
    let mut all = sim.gather_particles()?;
    std::mem::swap(&mut sim.particles, &mut all);
    let result = f(sim);
    std::mem::swap(&mut sim.particles, &mut all);
    Some(result)
}

/// Column names of `diagnostics.csv` before the probe columns.
pub const DIAGNOSTICS_COLUMNS: [&str; 14] = [
    "time_s",
    "dt_s",
    "n_particles",
    "n_fluid",
    "kinetic_energy_j_per_m",
    "max_speed_m_per_s",
    "mean_density_ratio",
    "max_density_ratio",
    "pressure_iterations",
    "pressure_relative_residual",
    "n_free_surface",
    "max_shift_m",
    "mean_shift_m",
    "fluid_lost",
];

/// Runs `sim` (built from `scene`) to the scene's end time, writing output to `options.out_dir`.
/// A divergence is not an error: the summary says `diverged`, the frames written so far stay,
/// and `last_good.vtu` holds the state before the failing step.
pub fn run(
    scene: &Scene,
    scene_file: &Path,
    sim: Simulation,
    derived: DerivedQuantities,
    options: &RunOptions,
) -> Result<RunOutcome, OutputError> {
    // The time loop runs on a worker of rayon's pool: each parallel loop of a step then starts
    // from inside the pool instead of waking it from outside, which costs a futex round trip per
    // loop, dozens per step.
    rayon::scope(|_| run_in_pool(scene, scene_file, sim, derived, options, None))
}

/// Continues the run saved in `checkpoint`. `sim` is a simulation built from `checkpoint.scene`
/// (its end time may have been extended) with `checkpoint.state` restored into it; output goes
/// on in `options.out_dir`, where rows and frames written after the checkpoint are replaced.
pub fn resume(
    checkpoint: Checkpoint,
    sim: Simulation,
    derived: DerivedQuantities,
    options: &RunOptions,
) -> Result<RunOutcome, OutputError> {
    let Checkpoint { scene, scene_file, runner, .. } = checkpoint;
    rayon::scope(|_| run_in_pool(&scene, &scene_file, sim, derived, options, Some(runner)))
}

fn csv_err(path: &Path) -> impl FnOnce(csv::Error) -> OutputError + '_ {
    move |e| io_err(path)(e.into())
}

/// Opens `diagnostics.csv`: a fresh file with its header, or the resumed run's file cut back to
/// its length at the checkpoint.
fn open_diagnostics(
    path: &Path,
    scene: &Scene,
    resumed: Option<u64>,
) -> Result<csv::Writer<std::fs::File>, OutputError> {
    match resumed {
        None => {
            let mut w = csv::Writer::from_path(path).map_err(csv_err(path))?;
            let mut header: Vec<String> = DIAGNOSTICS_COLUMNS.iter().map(|s| s.to_string()).collect();
            header.extend(scene.probes.iter().enumerate().map(|(k, p)| p.column_name(k)));
            w.write_record(&header).map_err(csv_err(path))?;
            Ok(w)
        }
        Some(bytes) => {
            let file = std::fs::OpenOptions::new().write(true).open(path).map_err(io_err(path))?;
            let len = file.metadata().map_err(io_err(path))?.len();
            if len < bytes {
                return Err(io_err(path)(std::io::Error::other(format!(
                    "it holds {len} bytes, the checkpoint expects at least {bytes}: it was cut or replaced \
                     after the checkpoint; restore it or start the run again"
                ))));
            }
            file.set_len(bytes).map_err(io_err(path))?;
            let mut file = file;
            std::io::Seek::seek(&mut file, std::io::SeekFrom::End(0)).map_err(io_err(path))?;
            Ok(csv::WriterBuilder::new().has_headers(false).from_writer(file))
        }
    }
}

fn run_in_pool(
    scene: &Scene,
    scene_file: &Path,
    mut sim: Simulation,
    derived: DerivedQuantities,
    options: &RunOptions,
    resumed: Option<RunnerState>,
) -> Result<RunOutcome, OutputError> {
    let out_dir = options.out_dir.as_path();
    // On a split run the first process writes every file; the others take part in the
    // collective calls that gather what it writes.
    let writes = sim.split().is_none_or(|s| s.rank() == 0);
    let diag_path = out_dir.join("diagnostics.csv");
    let diagnostics = if writes {
        std::fs::create_dir_all(out_dir).map_err(io_err(out_dir))?;
        Some(open_diagnostics(&diag_path, scene, resumed.as_ref().map(|r| r.diagnostics_bytes))?)
    } else {
        None
    };
    let started_at_time = sim.time;
    let resumed_at = resumed.as_ref().map(|_| sim.time);
    let frame_interval = scene.output.frame_interval;
    let diag_interval = scene.output.diagnostics_interval.unwrap_or(0.0);
    let mut progress = resumed.unwrap_or_else(|| RunnerState {
        next_frame: frame_interval,
        next_row: diag_interval,
        dt_min: Real::INFINITY,
        series: ProbeSeries { values: vec![Vec::new(); scene.probes.len()], ..ProbeSeries::default() },
        ..RunnerState::default()
    });
    let mut w = Writer {
        scene,
        out_dir,
        frames: std::mem::take(&mut progress.frames),
        diagnostics,
        probes: &scene.probes,
        series: std::mem::take(&mut progress.series),
        write_frames: options.write_frames,
    };
    // The bed output: sampled whenever the step crosses a multiple of its interval.
    let bed = scene.output.bed.as_ref().map(|b| {
        let phase = scene.fluids.iter().position(|f| f.name == b.fluid).unwrap_or(0) as u16;
        let (x_min, x_max) = (b.x_min.unwrap_or(scene.domain.min.0), b.x_max.unwrap_or(scene.domain.max.0));
        (b, phase, x_min, x_max)
    });
    let bed_csv = out_dir.join("bed_profiles.csv");
    let scour_csv = out_dir.join("scour.csv");
    let sample_bed = |sim: &mut Simulation| -> Result<(), OutputError> {
        let Some((b, phase, x_min, x_max)) = bed else { return Ok(()) };
        let Some(profile) = on_whole(sim, |whole| BedProfile::of(whole, b, phase, x_min, x_max)) else {
            return Ok(());
        };
        let (mut rows, mut scour) = (String::new(), String::new());
        profile.csv_rows(&mut rows);
        profile.scour_row(b.length_scale, &mut scour);
        for (path, text) in [(&bed_csv, rows), (&scour_csv, scour)] {
            append(path, &text)?;
        }
        Ok(())
    };
    // The velocity profiles: sampled whenever the step crosses start + k interval.
    let velocity = scene.output.velocity_profiles.as_ref().map(|v| {
        let bin = v.bin_width.unwrap_or(sim.reference().particle_spacing);
        (v, v.y_min.unwrap_or(scene.domain.min.1), scene.domain.max.1, bin)
    });
    let velocity_csv = out_dir.join("velocity_profiles.csv");
    let mut velocity_taken: Vec<VelocityProfile> = Vec::new();
    let mut sample_velocity = |sim: &mut Simulation| -> Result<(), OutputError> {
        let Some((_, y_min, y_max, bin)) = velocity else { return Ok(()) };
        let Some(profile) = on_whole(sim, |whole| VelocityProfile::of(whole, y_min, y_max, bin)) else {
            return Ok(());
        };
        if writes {
            let mut rows = String::new();
            profile.csv_rows(&mut rows);
            append(&velocity_csv, &rows)?;
        }
        velocity_taken.push(profile);
        Ok(())
    };
    // Index of the velocity sample a time has reached: −1 before the first.
    let velocity_index = |t: Real| {
        velocity.map_or(
            -1.0,
            |(v, ..)| if t + 1e-12 < v.start { -1.0 } else { ((t - v.start) / v.interval + 1e-9).floor() },
        )
    };
    if velocity.is_some() {
        if resumed_at.is_some() && writes {
            bed::cut_after(&velocity_csv, sim.time).map_err(io_err(&velocity_csv))?;
        } else {
            if writes {
                vtk::write_atomically(&velocity_csv, velocity_profile::HEADER.as_bytes())
                    .map_err(io_err(&velocity_csv))?;
            }
            if velocity_index(sim.time) >= 0.0 {
                sample_velocity(&mut sim)?;
            }
        }
    }
    if bed.is_some() {
        if !writes {
            sample_bed(&mut sim)?;
        } else if resumed_at.is_some() {
            bed::cut_after(&bed_csv, sim.time).map_err(io_err(&bed_csv))?;
            bed::cut_after(&scour_csv, sim.time).map_err(io_err(&scour_csv))?;
        } else {
            vtk::write_atomically(&bed_csv, bed::BED_PROFILE_HEADER.as_bytes()).map_err(io_err(&bed_csv))?;
            vtk::write_atomically(&scour_csv, bed::SCOUR_HEADER.as_bytes()).map_err(io_err(&scour_csv))?;
            sample_bed(&mut sim)?;
        }
    }
    let bar = if options.progress && writes { ProgressBar::new(1000) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {percent:>3}% {msg} ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    if started_at_time == 0.0 && sim.step == 0 {
        w.frame(&mut sim, format!("frame_{:05}.vtu", 0))?;
        w.row(&mut sim)?;
    }
    let end_time = scene.end_time;
    let profile_times: Vec<Real> = scene.output.profiles.as_ref().map_or(Vec::new(), |p| p.times.clone());
    let profile_bin =
        scene.output.profiles.as_ref().and_then(|p| p.bin_width).unwrap_or(2.0 * sim.reference().particle_spacing);
    let mut profiles: Vec<SurfaceProfiles> = Vec::new();
    let mut diagnosis = None;
    let mut interrupted = false;
    let mut last_checkpoint = Instant::now();
    let checkpoint_interval = std::time::Duration::from_secs_f64(scene.output.checkpoint_interval.min(1e9));
    let prior_wall = progress.wall_seconds;
    // Saves the whole state; the run's results do not depend on when this happens.
    // On a split run, a collective call: the state is gathered on the first process, which
    // writes it (the others return the path it is written to).
    let save = |w: &mut Writer<'_>, sim: &mut Simulation, progress: &mut RunnerState| -> Result<PathBuf, OutputError> {
        let Some(state) = sim.gathered_state() else { return Ok(out_dir.join(checkpoint::FILE_NAME)) };
        w.flush(&diag_path)?;
        progress.diagnostics_bytes = std::fs::metadata(&diag_path).map_err(io_err(&diag_path))?.len();
        progress.wall_seconds = prior_wall + started.elapsed().as_secs_f64();
        progress.frames = std::mem::take(&mut w.frames);
        progress.series = std::mem::take(&mut w.series);
        let written = checkpoint::write(out_dir, scene, scene_file, &state, progress);
        w.frames = std::mem::take(&mut progress.frames);
        w.series = std::mem::take(&mut progress.series);
        written.map_err(|e| match e {
            CheckpointError::Io { path, source } => OutputError { path, source },
            CheckpointError::Invalid { path, reason } => OutputError { path, source: std::io::Error::other(reason) },
        })
    };
    let mut warned_of_loss = sim.fluid_lost() > 0;
    let mut steps_halved = 0u64;
    // Steps stop within a small fraction of a step of the end time.
    while sim.time < end_time * (1.0 - 1e-12) && options.max_steps.is_none_or(|m| sim.step < m) {
        let time_before = sim.time;
        match sim.step() {
            Ok(report) => {
                progress.dt_sum += report.dt;
                progress.dt_min = progress.dt_min.min(report.dt);
                let (leaving, halvings) = (report.stats.n_leaving, report.halvings);
                progress.particle_steps += sim.particles.len() as f64;
                if halvings > 0 {
                    steps_halved += 1;
                    if writes && steps_halved == 1 {
                        bar.suspend(|| eprintln!(
                            "warning: the step to t = {:.4} s passed only at 1/{} of its time step (with the whole step, particles overlapped or left through a wall); a run that needs this often wants a smaller CFL number (steps_halved in summary.json)",
                            sim.time,
                            1u64 << halvings
                        ));
                    }
                }
                if writes && !warned_of_loss && leaving > 0 {
                    warned_of_loss = true;
                    // Shown under --quiet too (a hidden bar drops its own lines).
                    bar.suspend(|| eprintln!(
                        "warning: at t = {:.4} s fluid leaves through the open {} of the domain; it is removed and counted (fluid_lost in diagnostics.csv and summary.json), and the run stops past health.max_lost_fraction ({} %)",
                        sim.time,
                        sim.open_sides().describe(),
                        100.0 * scene.health.max_lost_fraction
                    ));
                }
            }
            Err(d) => {
                diagnosis = Some(d);
                break;
            }
        }
        if let Some((b, ..)) = bed
            && (sim.time / b.interval + 1e-9).floor() > (time_before / b.interval + 1e-9).floor()
        {
            sample_bed(&mut sim)?;
        }
        if velocity.is_some() && velocity_index(sim.time) > velocity_index(time_before) {
            sample_velocity(&mut sim)?;
        }
        if sim.time >= progress.next_row - 1e-12 {
            w.row(&mut sim)?;
            progress.next_row = sim.time + diag_interval;
        }
        if sim.time >= progress.next_frame - 1e-12 {
            let k = w.frames.len();
            w.frame(&mut sim, format!("frame_{k:05}.vtu"))?;
            progress.next_frame += frame_interval;
        }
        if let Some(&t) = profile_times.get(progress.profiles_written)
            && sim.time >= t - 1e-12
        {
            let (x_min, x_max) = (scene.domain.min.0, scene.domain.max.0);
            if let Some(profile) = on_whole(&mut sim, |whole| SurfaceProfiles::of(whole, x_min, x_max, profile_bin)) {
                profile.write(out_dir, &scene.name, sim.pressure_method())?;
                profiles.push(profile);
            }
            progress.profiles_written += 1;
        }
        if sim.step.is_multiple_of(20) {
            bar.set_position(((sim.time / end_time) * 1000.0) as u64);
            bar.set_message(format!("t = {:.4} s  dt = {:.2e} s", sim.time, sim.last_report().dt));
        }
        // A split run stops when any process is asked to, and saves when the first one's
        // clock says so: every process then makes the same collective calls.
        let asked = options.interrupt.as_ref().is_some_and(|flag| flag.load(Ordering::Relaxed));
        let due = writes && options.checkpoints && last_checkpoint.elapsed() >= checkpoint_interval;
        let (asked, due) = sim.agree_any([asked, due]);
        if asked {
            interrupted = true;
            break;
        }
        if due {
            save(&mut w, &mut sim, &mut progress)?;
            last_checkpoint = Instant::now();
        }
    }
    let status = if let Some(d) = &diagnosis {
        let path = out_dir.join("last_good.vtu");
        let o = &scene.output;
        if let Some(all) = sim.gather_particles() {
            vtk::write_vtu(&path, &all, &o.fields, sim.reference().n0, o.boundary_particles).map_err(io_err(&path))?;
        }
        bar.abandon_with_message(format!("diverged: {d}"));
        RunStatus::Diverged
    } else if interrupted {
        bar.abandon_with_message(format!("interrupted at t = {:.6} s", sim.time));
        RunStatus::Interrupted
    } else {
        if w.series.time.last() != Some(&sim.time) {
            w.row(&mut sim)?;
        }
        if w.write_frames && w.frames.last().map(|f| f.0) != Some(sim.time) {
            let k = w.frames.len();
            w.frame(&mut sim, format!("frame_{k:05}.vtu"))?;
        }
        bar.finish_and_clear();
        RunStatus::Done
    };
    let checkpoint =
        if options.checkpoints { Some(save(&mut w, &mut sim, &mut progress)?.display().to_string()) } else { None };
    w.flush(&diag_path)?;
    let per_process = sim.particles_per_process();
    let Some(per_process) = per_process else {
        // Not the writing process of a split run: its part is done.
        return Ok(RunOutcome {
            summary: RunSummary::of_follower((scene, scene_file), &sim, derived, (status, diagnosis), started_at_time),
            series: w.series,
            simulation: sim,
            profiles,
            bed: Vec::new(),
            velocity_profiles: velocity_taken,
        });
    };
    let wall_seconds = prior_wall + started.elapsed().as_secs_f64();
    let summary = RunSummary {
        scene: scene.name.clone(),
        scene_file: scene_file.display().to_string(),
        pressure_method: sim.pressure_method(),
        n_particles: per_process.iter().map(|p| p.0).sum(),
        n_fluid: sim.last_report().stats.n_fluid,
        n_processes: per_process.len(),
        particles_per_process: per_process.iter().map(|p| p.0).collect(),
        halo_copies_per_process: per_process.iter().map(|p| p.1).collect(),
        split_timing: sim.split().map(|s| s.timing()),
        // With those past an open side after the last step (removed at the next one's start).
        fluid_lost: sim.fluid_lost() + sim.last_report().stats.n_leaving as u64,
        steps_halved,
        n_steps: sim.step,
        wall_seconds,
        end_time,
        simulated_time: sim.time,
        mean_dt: if sim.step > 0 { progress.dt_sum / sim.step as f64 } else { 0.0 },
        min_dt: if progress.dt_min.is_finite() { progress.dt_min } else { 0.0 },
        particle_steps_per_second: if wall_seconds > 0.0 { progress.particle_steps / wall_seconds } else { 0.0 },
        n_frames: w.frames.len(),
        memory_bytes_per_particle_at_end: sim.heap_bytes() as f64 / sim.particles.len().max(1) as f64,
        status,
        diagnosis,
        derived,
        checkpoint,
        started_at_time,
    };
    let bed_profiles = match scene.output.bed.as_ref() {
        Some(b) => {
            let profiles = bed::read_back(out_dir, sim.time).map_err(io_err(&bed_csv))?;
            let chart = bed::chart(&profiles, b, &scene.name, sim.pressure_method());
            write_chart(&chart, out_dir, "bed_profiles", (1000, 500))?;
            profiles
        }
        None => Vec::new(),
    };
    let velocity_profiles = if velocity.is_some() && writes {
        let profiles = velocity_profile::read_back(out_dir, sim.time).map_err(io_err(&velocity_csv))?;
        let chart = velocity_profile::chart(&profiles, &scene.name, sim.pressure_method());
        write_chart(&chart, out_dir, "velocity_profiles", (700, 700))?;
        profiles
    } else {
        velocity_taken
    };
    let path = out_dir.join("summary.json");
    let json = serde_json::to_vec_pretty(&summary).map_err(|e| io_err(&path)(e.into()))?;
    vtk::write_atomically(&path, &json).map_err(io_err(&path))?;
    Ok(RunOutcome { summary, series: w.series, simulation: sim, profiles, bed: bed_profiles, velocity_profiles })
}
