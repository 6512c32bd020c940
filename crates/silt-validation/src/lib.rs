//! Validation: run the shipped cases and compare them with reference data.
//!
//! Owns the case definitions read from `validation/<case>/case.ron` ([`CaseSpec`]), the reference
//! tables (typed-in published tables in `validation/`, larger data read in place from
//! `../shared/reference/`), the error metrics ([`metrics`]), and the reports
//! (`validation.json`, `validation.md`). A case whose reference data is absent is reported as
//! `reference missing`, never as passed. `cargo xtask validate` is the entry point.

#![warn(missing_docs)]

pub mod checks;
pub mod golden;
pub mod metrics;
pub(crate) mod report;
pub mod stability;

pub use checks::{BagnoldLayer, Check, FilmLaw};
pub use report::{
    ACCURACY_FILE, AccuracyEntry, Figure, Record, ResolutionPoint, Status, Verdict, accuracy_summary, write_reports,
};

use checks::{CaseRun, Evaluation};
use serde::{Deserialize, Serialize};
use silt_pressure::Method;
use silt_runner::{RunOptions, RunStatus};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One validation case, from `validation/<name>/case.ron`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields, rename = "Case")]
pub struct CaseSpec {
    /// Scene file, relative to the workspace root.
    pub scene: PathBuf,
    /// Settings of the quick (CI) run.
    pub quick: QuickSettings,
    /// What is compared.
    pub check: Check,
    /// Largest allowed value of each metric.
    pub tolerances: BTreeMap<String, f64>,
    /// A pressure method's own targets (by method name, `wc` or `ppe`), which replace or add to
    /// `tolerances` for that method's record, e.g. `{"ppe": {"bottom_pressure_rel_error": 0.01}}`.
    #[serde(default)]
    pub method_tolerances: BTreeMap<String, BTreeMap<String, f64>>,
    /// A refinement study: the case is run again at each of these spacings [m] besides its own,
    /// and the profile error of each, with the order observed over all of them, is reported
    /// (film-profile and inclined-plane checks; for the landslide the change of its profiles).
    #[serde(default)]
    pub refinement: Option<Refinement>,
    /// The error this case puts on the accuracy–cost and convergence charts, per spacing.
    #[serde(default)]
    pub accuracy: Option<Accuracy>,
    /// The project's targets for this case that no tolerance enforces yet, by metric
    /// (`observed_order` is the accuracy metric's order over the refinement study): each is
    /// reported in the summary as met or missed with its figure, and does not decide a pass.
    /// A target that is met belongs in `tolerances`.
    #[serde(default)]
    pub targets: BTreeMap<String, Target>,
    /// Relative tolerance of the regression golden (see [`golden`]): each column may move by
    /// this fraction of its largest magnitude. Default 0.02.
    #[serde(default = "default_golden_tolerance")]
    pub golden_tolerance: f64,
    /// End time [s] of the full run instead of the scene's (none: the scene's): for a record
    /// that goes on longer than CI's quick run can afford, e.g. the dense submerged column,
    /// whose measured deposit still spreads after 18 s.
    #[serde(default)]
    pub full_end_time: Option<f64>,
}

fn default_golden_tolerance() -> f64 {
    0.02
}

/// The metric of a case's accuracy–cost point at each spacing.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Accuracy {
    /// Metric name (at another spacing h its value is `<metric>_at_l0_<h>`).
    pub metric: String,
    /// Only runs whose folder name contains this count in the cost (e.g. `slope_24` when the
    /// metric is of one slope of several); default: every run at that spacing.
    #[serde(default)]
    pub runs: Option<String>,
    /// Other codes' measured points on the same problem, relative to the workspace root (read in
    /// place): a CSV with `solver`, `scheme`, `spacing_m`, `wall_s_per_sim_s`, `threads` and a
    /// column named like `metric`.
    #[serde(default)]
    pub peers: Option<PathBuf>,
    /// The case's characteristic length [m] (a column's width, a layer's depth): `silt check`
    /// suggests a spacing for a similar scene as this length over the number of spacings that
    /// met the tolerance here.
    #[serde(default)]
    pub length_scale: Option<f64>,
    /// Other metrics also kept at each spacing of the study (`<name>_at_l0_<h>`), for the checks
    /// that do not run their own study. For each of these and `metric`, the study also gives
    /// `<name>_finest_over_coarsest`: the value at the finest spacing over that at the coarsest
    /// (below 1 where refining helped).
    #[serde(default)]
    pub also: Vec<String>,
}

/// Reads the peers' points of `accuracy` (empty with a note when the file is absent).
fn read_peers(root: &Path, accuracy: &Accuracy, notes: &mut Vec<String>) -> Vec<report::PeerPoint> {
    let Some(file) = &accuracy.peers else { return Vec::new() };
    let path = root.join(file);
    let read = || -> Result<(Vec<report::PeerPoint>, Vec<String>), String> {
        let mut reader = csv::Reader::from_path(&path).map_err(|e| e.to_string())?;
        let headers = reader.headers().map_err(|e| e.to_string())?.clone();
        let column = |name: &str| headers.iter().position(|h| h == name).ok_or(format!("no column {name}"));
        let (solver, scheme, spacing) = (column("solver")?, column("scheme")?, column("spacing_m")?);
        let (cost, threads, error) = (column("wall_s_per_sim_s")?, column("threads")?, column(&accuracy.metric)?);
        // Measured by `cargo xtask bench --peers`: each row says when and on what.
        let (date, machine) = (column("date").ok(), column("machine").ok());
        let mut machines = Vec::new();
        let mut points = Vec::new();
        for row in reader.records() {
            let row = row.map_err(|e| e.to_string())?;
            // A failed measurement (NaN) has no point on the chart.
            let number = |k: usize| row.get(k).and_then(|v| v.trim().parse::<f64>().ok()).filter(|v| v.is_finite());
            let (Some(c), Some(e)) = (number(cost), number(error)) else { continue };
            let solver = row.get(solver).unwrap_or("").split(" (").next().unwrap_or("").to_string();
            let when = date.and_then(|k| row.get(k)).map_or(String::new(), |d| format!(", {d}"));
            if let Some(m) = machine.and_then(|k| row.get(k)).filter(|m| !machines.contains(&m.to_string())) {
                machines.push(m.to_string());
            }
            points.push(report::PeerPoint {
                label: format!(
                    "{solver} {} l0 {}{when}",
                    row.get(scheme).unwrap_or(""),
                    row.get(spacing).unwrap_or("")
                ),
                wall_seconds_per_simulated_second: c,
                error: e,
                threads: number(threads).map_or(1, |t| t as usize),
            });
        }
        Ok((points, machines))
    };
    match read() {
        Ok((points, machines)) => {
            if !machines.is_empty() {
                notes.push(format!("peers measured on {} ({})", machines.join("; "), file.display()));
            }
            points
        }
        Err(e) => {
            notes.push(format!("peer data missing ({}: {e})", path.display()));
            Vec::new()
        }
    }
}

/// Spacings of a refinement study.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Refinement {
    /// Spacings [m] under `--quick`.
    pub quick: Vec<f64>,
    /// Spacings [m] of the full run.
    pub full: Vec<f64>,
}

impl CaseSpec {
    /// The extra spacings [m] of the refinement study for a quick or full run (none without one).
    pub fn refinement_spacings(&self, quick: bool) -> &[f64] {
        self.refinement.as_ref().map_or(&[], |r| if quick { &r.quick } else { &r.full })
    }

    /// The tolerances that judge a record of `method`.
    pub fn tolerances_for(&self, method: Method) -> BTreeMap<String, f64> {
        let mut t = self.tolerances.clone();
        if let Some(own) = self.method_tolerances.get(method.name()) {
            t.extend(own.iter().map(|(k, v)| (k.clone(), *v)));
        }
        t
    }
}

/// A target for a metric: a bound it should keep.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
pub enum Target {
    /// At most this value (an error).
    Max(f64),
    /// At least this value (an order of convergence).
    Min(f64),
}

impl Target {
    /// Whether `value` meets the target (NaN never does).
    pub fn met_by(&self, value: f64) -> bool {
        match *self {
            Target::Max(bound) => value <= bound,
            Target::Min(bound) => value >= bound,
        }
    }
    /// `target ≤ 0.02, met` (or `missed`) for `value`: how reports show it.
    pub fn describe(&self, value: f64) -> String {
        format!("target {self}, {}", if self.met_by(value) { "met" } else { "missed" })
    }
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Target::Max(bound) => write!(f, "≤ {bound}"),
            Target::Min(bound) => write!(f, "≥ {bound}"),
        }
    }
}

/// Coarser settings for `--quick`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct QuickSettings {
    /// Particle spacing [m].
    pub particle_spacing: f64,
    /// End time [s].
    pub end_time: f64,
    /// The pressure methods the quick run uses (default both): a case that one method cannot
    /// run within the CI's time is quick-run under the other only, its record for the first
    /// reported as not run; the full run always uses both.
    #[serde(default = "all_methods")]
    pub methods: Vec<Method>,
}

fn all_methods() -> Vec<Method> {
    Method::ALL.to_vec()
}

/// Validation that could not even start or finish.
#[derive(Debug, thiserror::Error)]
pub enum ValidationError {
    /// A case or reference file is unreadable.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The scene is invalid.
    #[error("{0}")]
    Scene(#[from] silt_scene::SceneError),
    /// Output could not be written.
    #[error("{0}")]
    Output(#[from] silt_runner::OutputError),
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> ValidationError {
    ValidationError::File { path: path.to_path_buf(), message: e.to_string() }
}

/// Names of the cases under `validation/` (folders holding a `case.ron`), sorted.
pub fn case_names(root: &Path) -> Result<Vec<String>, ValidationError> {
    let dir = root.join("validation");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).map_err(|e| file_error(&dir, e))? {
        let entry = entry.map_err(|e| file_error(&dir, e))?;
        if entry.path().join("case.ron").is_file() {
            names.push(entry.file_name().to_string_lossy().into_owned());
        }
    }
    names.sort();
    Ok(names)
}

/// Reads `validation/<name>/case.ron`.
pub fn load_case(root: &Path, name: &str) -> Result<CaseSpec, ValidationError> {
    let path = root.join("validation").join(name).join("case.ron");
    let text = std::fs::read_to_string(&path).map_err(|e| file_error(&path, e))?;
    let spec: CaseSpec = ron::from_str(&text).map_err(|e| file_error(&path, e))?;
    if let Some(t) = spec.full_end_time
        && !(t.is_finite() && t > 0.0)
    {
        return Err(file_error(&path, format!("full_end_time is {t}: give a positive end time [s], or leave it out")));
    }
    Ok(spec)
}

/// Options of a validation run.
#[derive(Clone, Debug)]
pub struct ValidateOptions {
    /// Workspace root (holds `cases/` and `validation/`).
    pub root: PathBuf,
    /// Coarse, short runs.
    pub quick: bool,
    /// Report directory; runs go to `<report>/runs/<case>_<method>`.
    pub report_dir: PathBuf,
    /// Show progress bars.
    pub progress: bool,
    /// Particle spacing [m] instead of the scene's or the quick one (refinement studies, the
    /// benchmarks): one run at that spacing, with no refinement study of its own.
    pub particle_spacing: Option<f64>,
    /// Rewrite the regression goldens (`validation/<case>/golden_<method>.csv`) from this run
    /// instead of comparing with them; only under `quick`.
    pub bless: bool,
}

/// Runs one case with the scene's own pressure method and evaluates its metrics.
pub fn run_case(name: &str, options: &ValidateOptions) -> Result<Record, ValidationError> {
    run_case_with(name, None, options)
}

/// Runs one case with pressure method `method` (`None`: the scene's own).
pub fn run_case_with(name: &str, method: Option<Method>, options: &ValidateOptions) -> Result<Record, ValidationError> {
    run_case_until(name, method, None, options)
}

/// As [`run_case_with`], ending at `end_time` [s] instead of the scene's (or the quick) end time
/// when given.
pub fn run_case_until(
    name: &str,
    method: Option<Method>,
    end_time: Option<f64>,
    options: &ValidateOptions,
) -> Result<Record, ValidationError> {
    run_case_in(name, method, end_time, options, None)
}

/// As [`run_case_until`]; `nested` is the run folder of a refinement run of the generic study
/// (which makes no study of its own).
fn run_case_in(
    name: &str,
    method: Option<Method>,
    end_time: Option<f64>,
    options: &ValidateOptions,
    nested: Option<&Path>,
) -> Result<Record, ValidationError> {
    let spec = load_case(&options.root, name)?;
    let scene_path = options.root.join(&spec.scene);
    let scene = case_scene(&spec, &scene_path, method, end_time, options)?;
    let method = scene.method();
    if options.quick && nested.is_none() && !spec.quick.methods.contains(&method) {
        let why = format!(
            "not run in --quick under {method}: the case's quick run is {} only (its cost; see validation/{name}/case.ron); --full runs it",
            spec.quick.methods.iter().map(|m| m.to_string()).collect::<Vec<_>>().join(" and ")
        );
        return Ok(Record::not_run(name, method, scene.particle_spacing, &spec, why));
    }
    let case_dir = options.root.join("validation").join(name);
    let check = spec.check.kind();
    // Reference data first: a case without its reference is not run at all.
    let references = match check.references(&options.root, &case_dir) {
        Ok(tables) => tables,
        Err(e) => return Ok(Record::reference_missing(name, method, scene.particle_spacing, &spec, e)),
    };
    let run_dir = nested
        .map(Path::to_path_buf)
        .unwrap_or_else(|| options.report_dir.join("runs").join(format!("{name}_{method}")));
    // Every run of the record (the case's own, variants, refinement) counts in its cost. The
    // checks that run their own variants (slopes, aspect ratios) skip the scene's own run.
    let cost = RunCost::default();
    let main = if check.runs_own_variants() {
        None
    } else {
        Some(run_scene(&scene, &scene_path, &run_dir, options.progress, &cost)?)
    };
    let run = CaseRun {
        name,
        method,
        spec: &spec,
        scene: &scene,
        scene_path: &scene_path,
        case_dir: &case_dir,
        run_dir: &run_dir,
        options,
        cost: &cost,
        main: main.as_ref(),
        refinement_run: nested.is_some(),
    };
    let Evaluation { mut values, figures, mut notes } = check.evaluate(&run, references)?;
    // The accuracy study: the case's metric at each spacing of its refinement, for the checks
    // that do not run their own study (those put `<metric>_at_l0_<h>` in the values themselves).
    if let (None, false, Some(accuracy)) = (nested, check.runs_own_study(), &spec.accuracy) {
        accuracy_study(&run, accuracy, end_time, &mut values)?;
    }
    let resolution = spec.accuracy.as_ref().map_or(Vec::new(), |accuracy| resolution_points(&run, accuracy, &values));
    let peers = match (&spec.accuracy, nested) {
        (Some(accuracy), None) => read_peers(&options.root, accuracy, &mut notes),
        _ => Vec::new(),
    };
    let mut tolerances = spec.tolerances_for(method);
    if let (None, None, Some(series)) = (nested, options.particle_spacing, cost.first_series.borrow().as_ref()) {
        compare_golden(&run, series, &mut values, &mut tolerances, &mut notes)?;
    }
    Ok(finish_record(&run, values, tolerances, resolution, peers, figures, notes))
}

/// The case's scene with the quick settings, the spacing, end time and pressure method asked
/// for.
fn case_scene(
    spec: &CaseSpec,
    scene_path: &Path,
    method: Option<Method>,
    end_time: Option<f64>,
    options: &ValidateOptions,
) -> Result<silt_scene::Scene, ValidationError> {
    let mut scene = silt_scene::load(scene_path)?;
    if options.quick {
        scene = scene.with_particle_spacing(spec.quick.particle_spacing);
        scene.end_time = spec.quick.end_time;
    } else if let Some(t) = spec.full_end_time {
        scene.end_time = t;
    }
    if let Some(l0) = options.particle_spacing {
        scene = scene.with_particle_spacing(l0);
    }
    if let Some(t) = end_time {
        scene.end_time = t;
    }
    if let Some(m) = method {
        scene = scene.with_pressure_method(m).map_err(|e| scene_error(scene_path, e))?;
    }
    Ok(scene)
}

/// The generic refinement study: the whole case again at each spacing of its refinement (in
/// `<run folder>/l0_<h>`), its runs counted in the record's cost and its accuracy metric put in
/// `values` as `<metric>_at_l0_<h>`.
fn accuracy_study(
    run: &CaseRun<'_>,
    accuracy: &Accuracy,
    end_time: Option<f64>,
    values: &mut BTreeMap<String, f64>,
) -> Result<(), ValidationError> {
    let cost = run.cost;
    for &h in run.refinement_spacings() {
        let dir = run.run_dir.join(format!("l0_{h}"));
        let refined = ValidateOptions { particle_spacing: Some(h), ..run.options.clone() };
        let r = run_case_in(run.name, Some(run.method), end_time, &refined, Some(&dir))?;
        cost.steps.set(cost.steps.get() + r.n_steps);
        cost.wall_seconds.set(cost.wall_seconds.get() + r.wall_seconds);
        // With a filter on the runs that count (one variant of several), the refined record's
        // own point has already applied it: its cost is that variant's, under the filter's name.
        let (wall_seconds, folder) = match (&accuracy.runs, r.resolution.first()) {
            (Some(only), Some(point)) => (point.wall_seconds, format!("l0_{h}/{only}")),
            _ => (r.wall_seconds, format!("l0_{h}")),
        };
        cost.runs.borrow_mut().push(RunRow {
            spacing: h,
            wall_seconds,
            simulated_time: r.simulated_time,
            n_fluid: r.n_fluid,
            folder,
        });
        for metric in std::iter::once(&accuracy.metric).chain(&accuracy.also) {
            let value = r.metrics.get(metric).copied().unwrap_or(f64::NAN);
            values.insert(format!("{metric}_at_l0_{h}"), value);
        }
    }
    let l0 = run.scene.particle_spacing;
    let spacings = run.refinement_spacings().iter().copied().chain([l0]);
    let (finest, coarsest) = spacings.fold((l0, l0), |(lo, hi), h| (lo.min(h), hi.max(h)));
    if finest < coarsest {
        let at = |metric: &str, h: f64| {
            let key = if h == l0 { metric.to_string() } else { format!("{metric}_at_l0_{h}") };
            values.get(&key).copied().unwrap_or(f64::NAN)
        };
        let ratios: Vec<(String, f64)> = std::iter::once(&accuracy.metric)
            .chain(&accuracy.also)
            .map(|metric| (format!("{metric}_finest_over_coarsest"), at(metric, finest) / at(metric, coarsest)))
            .collect();
        values.extend(ratios);
    }
    Ok(())
}

/// The accuracy metric and the cost of its runs at each spacing of the record that has both.
fn resolution_points(run: &CaseRun<'_>, accuracy: &Accuracy, values: &BTreeMap<String, f64>) -> Vec<ResolutionPoint> {
    let l0 = run.scene.particle_spacing;
    let mut spacings = vec![l0];
    spacings.extend(run.refinement_spacings().iter().filter(|&&h| h != l0));
    let runs = run.cost.runs.borrow();
    spacings
        .iter()
        .filter_map(|&h| {
            let key = if h == l0 { accuracy.metric.clone() } else { format!("{}_at_l0_{h}", accuracy.metric) };
            let error = *values.get(&key)?;
            let counted: Vec<_> = runs
                .iter()
                .filter(|r| r.spacing == h && accuracy.runs.as_ref().is_none_or(|f| r.folder.contains(f.as_str())))
                .collect();
            if counted.is_empty() {
                return None;
            }
            Some(ResolutionPoint {
                particle_spacing: h,
                error,
                wall_seconds: counted.iter().map(|r| r.wall_seconds).sum(),
                simulated_seconds: counted.iter().map(|r| r.simulated_time).fold(0.0, f64::max),
                n_fluid: counted.iter().map(|r| r.n_fluid).max().unwrap_or(0),
            })
        })
        .collect()
}

/// Compares the first run's diagnostics `series` with the case's regression golden (or
/// rewrites the golden under `--bless --quick`): `golden_deviation` and its tolerance 1.
fn compare_golden(
    run: &CaseRun<'_>,
    series: &silt_runner::ProbeSeries,
    values: &mut BTreeMap<String, f64>,
    tolerances: &mut BTreeMap<String, f64>,
    notes: &mut Vec<String>,
) -> Result<(), ValidationError> {
    let (scene, options, spec) = (run.scene, run.options, run.spec);
    let file = golden::path(run.case_dir, run.method);
    let settings = format!(
        "{} l0 {} m to {} s",
        if options.quick { "quick" } else { "full" },
        scene.particle_spacing,
        scene.end_time
    );
    let names: Vec<String> = scene.probes.iter().enumerate().map(|(k, p)| p.column_name(k)).collect();
    if options.bless && options.quick {
        golden::bless(&file, series, &names, &settings)
            .map_err(|e| ValidationError::File { path: file.clone(), message: e.to_string() })?;
        notes.push(format!("golden rewritten: {}", file.display()));
    } else {
        match golden::compare(&file, series, &names, &settings, spec.golden_tolerance) {
            golden::Comparison::Compared(deviation, worst) => {
                values.insert(golden::METRIC.to_string(), deviation);
                tolerances.insert(golden::METRIC.to_string(), 1.0);
                if deviation > 1.0 {
                    notes.push(format!(
                        "regression: {worst} is off its golden by {:.1} × the {} tolerance",
                        deviation, spec.golden_tolerance
                    ));
                }
            }
            golden::Comparison::NotCompared(why) => notes.push(why),
        }
    }
    Ok(())
}

/// The record of a finished case: its cost, the check's metrics and figures, and whether it
/// passed.
fn finish_record(
    run: &CaseRun<'_>,
    values: BTreeMap<String, f64>,
    tolerances: BTreeMap<String, f64>,
    resolution: Vec<ResolutionPoint>,
    peers: Vec<report::PeerPoint>,
    figures: Vec<Figure>,
    notes: Vec<String>,
) -> Record {
    let (scene, spec, cost) = (run.scene, run.spec, run.cost);
    let summary = run.main.map(|m| &m.0.summary);
    let diverged = summary.is_some_and(|s| s.status == RunStatus::Diverged);
    let last = cost.last.get();
    let mut rheologies: Vec<String> = scene
        .fluids
        .iter()
        .filter(|f| scene.regions.iter().any(|r| r.fluid == f.name))
        .map(|f| f.rheology.name().to_string())
        .collect();
    rheologies.sort();
    rheologies.dedup();
    let mut record = Record {
        case: run.name.to_string(),
        method: run.method,
        particle_spacing: scene.particle_spacing,
        n_particles: last.0,
        n_fluid: last.1,
        n_steps: cost.steps.get(),
        wall_seconds: cost.wall_seconds.get(),
        threads: rayon::current_num_threads(),
        simulated_time: summary.map_or(last.2, |s| s.simulated_time),
        metrics: values,
        tolerances,
        targets: spec.targets.clone(),
        accuracy_metric: spec.accuracy.as_ref().map(|a| a.metric.clone()),
        resolution,
        peers,
        rheologies,
        length_scale: spec.accuracy.as_ref().and_then(|a| a.length_scale),
        figures,
        passed: false,
        status: if diverged { Status::Diverged } else { Status::Evaluated },
        note: summary
            .and_then(|s| s.diagnosis.as_ref())
            .map(|d| d.to_string())
            .into_iter()
            .chain(notes)
            .reduce(|a, b| format!("{a}; {b}")),
    };
    record.passed = !diverged && record.within_tolerances();
    record
}

/// One run of a record: what the accuracy study needs of it.
struct RunRow {
    /// Particle spacing [m].
    spacing: f64,
    /// Wall time [s].
    wall_seconds: f64,
    /// Simulated time [s].
    simulated_time: f64,
    /// Fluid particles.
    n_fluid: usize,
    /// Its folder name (selects the runs of one variant).
    folder: String,
}

/// A scene problem found after loading (an override, the build), placed in its file.
pub(crate) fn scene_error(scene_path: &Path, e: silt_scene::Invalid) -> ValidationError {
    let source = std::fs::read_to_string(scene_path).unwrap_or_default();
    ValidationError::Scene(e.locate(scene_path, &source))
}

/// What the runs of one record cost, summed over all of them.
#[derive(Default)]
pub(crate) struct RunCost {
    steps: std::cell::Cell<u64>,
    wall_seconds: std::cell::Cell<f64>,
    /// Particles, fluid particles and simulated time of the latest run.
    last: std::cell::Cell<(usize, usize, f64)>,
    /// Each run of the record.
    runs: std::cell::RefCell<Vec<RunRow>>,
    /// The first run's diagnostics series (the regression golden's).
    first_series: std::cell::RefCell<Option<silt_runner::ProbeSeries>>,
}

/// Builds and runs `scene` into `out_dir` (no frames), adding its cost to `cost`; returns the
/// outcome and the initial particle count.
pub(crate) fn run_scene(
    scene: &silt_scene::Scene,
    scene_path: &Path,
    out_dir: &Path,
    progress: bool,
    cost: &RunCost,
) -> Result<(silt_runner::RunOutcome, usize), ValidationError> {
    let built = scene.build().map_err(|e| scene_error(scene_path, e))?;
    let n_initial = built.simulation.particles.len();
    let run_options = RunOptions { progress, write_frames: false, checkpoints: false, ..RunOptions::new(out_dir) };
    let outcome = silt_runner::run(scene, scene_path, built.simulation, built.derived, &run_options)?;
    let s = &outcome.summary;
    cost.steps.set(cost.steps.get() + s.n_steps);
    cost.wall_seconds.set(cost.wall_seconds.get() + s.wall_seconds);
    cost.last.set((s.n_particles, s.n_fluid, s.simulated_time));
    let folder = out_dir.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    cost.runs.borrow_mut().push(RunRow {
        spacing: scene.particle_spacing,
        wall_seconds: s.wall_seconds,
        simulated_time: s.simulated_time,
        n_fluid: s.n_fluid,
        folder,
    });
    cost.first_series.borrow_mut().get_or_insert_with(|| outcome.series.clone());
    Ok((outcome, n_initial))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_run_takes_the_case_s_full_end_time_and_a_quick_one_its_quick_end_time() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let spec = load_case(&root, "submerged_collapse_dense").unwrap();
        assert_eq!(spec.full_end_time, Some(20.0));
        let scene_path = root.join(&spec.scene);
        let options = |quick| ValidateOptions {
            root: root.clone(),
            quick,
            report_dir: std::env::temp_dir(),
            progress: false,
            particle_spacing: None,
            bless: false,
        };
        let end = |quick, end_time| case_scene(&spec, &scene_path, None, end_time, &options(quick)).unwrap().end_time;
        assert_eq!(end(false, None), 20.0);
        assert_eq!(end(true, None), spec.quick.end_time);
        // A caller's own end time (the long-run checks' holds) wins over both.
        assert_eq!(end(false, Some(1.5)), 1.5);
        // A case without one keeps its scene's end time in a full run.
        let loose = load_case(&root, "submerged_collapse_loose").unwrap();
        let loose_path = root.join(&loose.scene);
        let scene = silt_scene::load(&loose_path).unwrap();
        assert_eq!(case_scene(&loose, &loose_path, None, None, &options(false)).unwrap().end_time, scene.end_time);
    }

    #[test]
    fn a_case_with_a_non_positive_full_end_time_is_refused_naming_the_field() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let text = std::fs::read_to_string(root.join("validation/submerged_collapse_dense/case.ron")).unwrap();
        let bad = text.replace("full_end_time: Some(20.0)", "full_end_time: Some(-1.0)");
        assert_ne!(bad, text);
        let dir = std::env::temp_dir().join(format!("silt_full_end_time_{}", std::process::id()));
        std::fs::create_dir_all(dir.join("validation/bad")).unwrap();
        std::fs::write(dir.join("validation/bad/case.ron"), bad).unwrap();
        let message = load_case(&dir, "bad").unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(message.contains("case.ron") && message.contains("full_end_time"), "{message}");
    }
}
