//! `validation.json` and `validation.md`.

use crate::CaseSpec;
use serde::{Deserialize, Deserializer, Serialize};
use silt_plot::{Chart, Mark, Series};
use silt_pressure::Method;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// How a case was judged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Run and compared.
    Evaluated,
    /// The run diverged.
    Diverged,
    /// The reference data is absent: not run, never passed.
    ReferenceMissing,
    /// Not run with this method in a quick validation (the case's `quick.methods`).
    NotRun,
}

/// One run of one case with one method: a row of `validation.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Record {
    /// Case name.
    pub case: String,
    /// Pressure method (`wc`, `ppe`).
    pub method: Method,
    /// Particle spacing [m].
    pub particle_spacing: f64,
    /// Particles (all kinds) at the end.
    pub n_particles: usize,
    /// Fluid particles at the end.
    pub n_fluid: usize,
    /// Steps.
    pub n_steps: u64,
    /// Wall-clock seconds of the run.
    pub wall_seconds: f64,
    /// Threads the run had (its rayon pool; 0 where it did not run).
    #[serde(default)]
    pub threads: usize,
    /// Simulated time reached [s].
    pub simulated_time: f64,
    /// Metric values by name.
    pub metrics: BTreeMap<String, f64>,
    /// Largest allowed value by metric name.
    pub tolerances: BTreeMap<String, f64>,
    /// The case's targets that no tolerance enforces (see [`crate::CaseSpec::targets`]).
    #[serde(default)]
    pub targets: BTreeMap<String, crate::Target>,
    /// The metric on the accuracy–cost and convergence charts, if the case has one.
    pub accuracy_metric: Option<String>,
    /// That metric and the cost at each spacing of the case's study.
    pub resolution: Vec<ResolutionPoint>,
    /// Other codes' measured accuracy and cost on the same problem, for the chart.
    pub peers: Vec<PeerPoint>,
    /// The rheologies of the case's fluids (`Newtonian`, `μ(I)`, ...), for finding a similar
    /// case to a user's scene.
    pub rheologies: Vec<String>,
    /// The case's characteristic length [m] (column width, depth), which relates its spacings
    /// to another scene's.
    pub length_scale: Option<f64>,
    /// Chart data: the measured quantity against its reference (not in the JSON).
    #[serde(skip)]
    pub figures: Vec<Figure>,
    /// Every toleranced metric within its tolerance, and the run did not diverge.
    pub passed: bool,
    /// Evaluated, diverged or reference missing.
    pub status: Status,
    /// Diagnosis or reason, if any.
    pub note: Option<String>,
}

/// How a record counts in the summary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Every toleranced metric within its tolerance.
    Passed,
    /// Evaluated, but no tolerance judges the case's physics (at most its regression golden):
    /// its figures are reported, not judged, and do not count as passed.
    Reported,
    /// A toleranced metric out of tolerance, or the run diverged.
    Failed,
    /// The case's reference data is absent: not run.
    ReferenceMissing,
    /// Not run with this method in a quick validation.
    NotRun,
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(match self {
            Verdict::Passed => "passed",
            Verdict::Reported => "reported (no tolerance)",
            Verdict::Failed => "FAILED",
            Verdict::ReferenceMissing => "REFERENCE MISSING",
            Verdict::NotRun => "not run (quick)",
        })
    }
}

impl Record {
    /// How this record counts: a diverged run fails, and a run with no tolerance is reported.
    pub fn verdict(&self) -> Verdict {
        match self.status {
            Status::ReferenceMissing => Verdict::ReferenceMissing,
            Status::NotRun => Verdict::NotRun,
            Status::Diverged => Verdict::Failed,
            Status::Evaluated if !self.passed => Verdict::Failed,
            Status::Evaluated if self.tolerances.keys().all(|k| k == crate::golden::METRIC) => Verdict::Reported,
            Status::Evaluated => Verdict::Passed,
        }
    }

    /// The observed order of the accuracy metric over the record's spacings (NaN without a
    /// study): negative where the error rises as the particles get finer.
    pub fn observed_order(&self) -> f64 {
        let points: Vec<(f64, f64)> = self.resolution.iter().map(|p| (p.particle_spacing, p.error)).collect();
        crate::metrics::observed_order(&points)
    }

    /// Each target with the record's value of its metric and whether it is met. Left out: a
    /// metric of a spacing this run did not have (a full run's `_at_l0_0.01` in a quick record)
    /// and `observed_order` without a study. Any other metric the record lacks (a variant that
    /// diverged and reports `*_diverged` instead) is NaN: missed.
    pub fn target_outcomes(&self) -> Vec<(&str, crate::Target, f64, bool)> {
        self.targets
            .iter()
            .filter_map(|(metric, target)| {
                let value = if metric == "observed_order" {
                    Some(self.observed_order()).filter(|_| !self.resolution.is_empty())
                } else if metric.contains("_at_l0_") {
                    self.metrics.get(metric).copied()
                } else {
                    Some(self.metrics.get(metric).copied().unwrap_or(f64::NAN))
                }?;
                Some((metric.as_str(), *target, value, target.met_by(value)))
            })
            .collect()
    }

    /// A record for a case not run with `method` in a quick validation.
    pub fn not_run(case: &str, method: Method, particle_spacing: f64, spec: &CaseSpec, why: String) -> Record {
        Record { status: Status::NotRun, ..Record::reference_missing(case, method, particle_spacing, spec, why) }
    }

    /// A record for a case whose reference data is absent.
    pub fn reference_missing(
        case: &str,
        method: Method,
        particle_spacing: f64,
        spec: &CaseSpec,
        why: String,
    ) -> Record {
        Record {
            case: case.to_string(),
            method,
            particle_spacing,
            n_particles: 0,
            n_fluid: 0,
            n_steps: 0,
            wall_seconds: 0.0,
            threads: 0,
            simulated_time: 0.0,
            metrics: BTreeMap::new(),
            tolerances: spec.tolerances_for(method),
            targets: spec.targets.clone(),
            accuracy_metric: spec.accuracy.as_ref().map(|a| a.metric.clone()),
            resolution: Vec::new(),
            peers: Vec::new(),
            rheologies: Vec::new(),
            length_scale: spec.accuracy.as_ref().and_then(|a| a.length_scale),
            figures: Vec::new(),
            passed: false,
            status: Status::ReferenceMissing,
            note: Some(why),
        }
    }

    /// True when every toleranced metric exists, is finite and is within its tolerance.
    pub fn within_tolerances(&self) -> bool {
        self.tolerances.iter().all(|(name, tol)| self.metrics.get(name).is_some_and(|v| v.is_finite() && *v <= *tol))
    }
}

/// File name of the accuracy summary that `silt check` reads (`validation/accuracy_cost.json` in
/// the repository, rewritten by `--bless`).
pub const ACCURACY_FILE: &str = "accuracy_cost.json";

/// One case × method of the accuracy summary: an element of the JSON array in [`ACCURACY_FILE`],
/// written by the validation and read by `silt check`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AccuracyEntry {
    /// Case.
    pub case: String,
    /// Pressure method.
    pub method: Method,
    /// The case's rheologies.
    pub rheologies: Vec<String>,
    /// Its characteristic length [m].
    pub length_scale: Option<f64>,
    /// The accuracy metric.
    pub metric: String,
    /// Its tolerance, if it has one.
    pub tolerance: Option<f64>,
    /// `(spacing [m], error, wall seconds per simulated second)` at each spacing; a value that is
    /// not finite is written as `null` (JSON has no NaN) and read back as NaN.
    #[serde(deserialize_with = "points_with_gaps")]
    pub points: Vec<(f64, f64, f64)>,
}

/// Reads [`AccuracyEntry::points`], a `null` as NaN.
fn points_with_gaps<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<(f64, f64, f64)>, D::Error> {
    let points = Vec::<(Option<f64>, Option<f64>, Option<f64>)>::deserialize(deserializer)?;
    let value = |v: Option<f64>| v.unwrap_or(f64::NAN);
    Ok(points.into_iter().map(|(h, e, c)| (value(h), value(e), value(c))).collect())
}

/// The accuracy–cost data of the records, for `silt check`'s spacing suggestion.
pub fn accuracy_summary(records: &[Record]) -> Vec<AccuracyEntry> {
    records
        .iter()
        .filter(|r| !r.resolution.is_empty())
        .filter_map(|r| {
            let metric = r.accuracy_metric.clone()?;
            Some(AccuracyEntry {
                case: r.case.clone(),
                method: r.method,
                rheologies: r.rheologies.clone(),
                length_scale: r.length_scale,
                tolerance: r.tolerances.get(&metric).copied(),
                metric,
                points: r.resolution.iter().map(|p| (p.particle_spacing, p.error, p.cost())).collect(),
            })
        })
        .collect()
}

/// One point of the accuracy–cost and convergence charts.
#[derive(Clone, Debug, Serialize)]
pub struct ResolutionPoint {
    /// Particle spacing [m].
    pub particle_spacing: f64,
    /// The case's accuracy metric at this spacing.
    pub error: f64,
    /// Wall time of the runs at this spacing that the metric comes from [s].
    pub wall_seconds: f64,
    /// Simulated time of those runs [s].
    pub simulated_seconds: f64,
    /// Fluid particles.
    pub n_fluid: usize,
}

impl ResolutionPoint {
    /// Wall seconds per simulated second.
    pub fn cost(&self) -> f64 {
        self.wall_seconds / self.simulated_seconds
    }
}

/// Another code's measured point on the same problem.
#[derive(Clone, Debug, Serialize)]
pub struct PeerPoint {
    /// Solver, scheme and spacing.
    pub label: String,
    /// Wall seconds per simulated second.
    pub wall_seconds_per_simulated_second: f64,
    /// The same error metric.
    pub error: f64,
    /// Threads it ran on.
    pub threads: usize,
}

/// The data of one chart from one record; the records of a case share a chart by `key`.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Chart key within the case (file `<case>_<key>.png`).
    pub key: String,
    /// Title.
    pub title: String,
    /// x label with unit.
    pub x_label: String,
    /// y label with unit.
    pub y_label: String,
    /// The record's series (reference series repeat across records and are drawn once).
    pub series: Vec<Series>,
}

const CHART_SIZE: (u32, u32) = (900, 620);

/// Writes `chart` as `<dir>/<stem>.png` and `.svg` of `size` pixels.
pub(crate) fn write_chart(dir: &Path, stem: &str, chart: &Chart, size: (u32, u32)) -> std::io::Result<()> {
    let fail = |e: silt_plot::PlotError| std::io::Error::other(e.to_string());
    silt_plot::write_png(chart, &dir.join(format!("{stem}.png")), size).map_err(fail)?;
    silt_plot::write_svg(chart, &dir.join(format!("{stem}.svg")), size).map_err(fail)
}

/// The points not beaten by another on both cost and error, by increasing cost.
pub(crate) fn pareto_front(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut sorted: Vec<(f64, f64)> = points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut front: Vec<(f64, f64)> = Vec::new();
    for p in sorted {
        if front.last().is_none_or(|last| p.1 < last.1) {
            front.push(p);
        }
    }
    front
}

fn log_point(cost: f64, error: f64) -> (f64, f64) {
    if cost > 0.0 && error > 0.0 { (cost.log10(), error.log10()) } else { (f64::NAN, f64::NAN) }
}

/// Writes the charts and returns the markdown that embeds them.
fn write_charts(dir: &Path, records: &[Record]) -> std::io::Result<String> {
    let mut md = String::new();
    let mut cases: Vec<&str> = records.iter().map(|r| r.case.as_str()).collect();
    cases.dedup();
    let evaluated = |case: &str| -> Vec<&Record> {
        records
            .iter()
            .filter(|r| r.case == case && !matches!(r.status, Status::ReferenceMissing | Status::NotRun))
            .collect()
    };
    // Accuracy against cost, all cases.
    let mut overview = Chart {
        title: "Accuracy against cost: each case's error at each spacing".into(),
        x_label: "log₁₀ wall time per simulated second [s/s]".into(),
        y_label: "log₁₀ error (each case's own metric)".into(),
        ..Chart::default()
    };
    let mut convergence = Chart {
        title: "Convergence: error against particle spacing".into(),
        x_label: "log₁₀ particle spacing l0 [m]".into(),
        y_label: "log₁₀ error".into(),
        ..Chart::default()
    };
    let mut case_sections = String::new();
    for case in &cases {
        let runs = evaluated(case);
        let mut chart = Chart {
            x_label: "log₁₀ wall time per simulated second [s/s]".into(),
            y_label: String::new(),
            ..Chart::default()
        };
        let mut all_points = Vec::new();
        for r in &runs {
            let Some(metric) = &r.accuracy_metric else { continue };
            if r.resolution.is_empty() {
                continue;
            }
            chart.title = format!("{case}: {metric} against cost");
            chart.y_label = format!("log₁₀ {metric}");
            // Coarse to fine, so that each method's line runs from cheap to costly.
            let mut resolution = r.resolution.clone();
            resolution.sort_by(|a, b| b.particle_spacing.total_cmp(&a.particle_spacing));
            let points: Vec<(f64, f64)> = resolution.iter().map(|p| log_point(p.cost(), p.error)).collect();
            all_points.extend(resolution.iter().map(|p| (p.cost(), p.error)));
            let spacings: Vec<String> = resolution.iter().map(|p| format!("{}", p.particle_spacing)).collect();
            let name = format!("{} l0 {}", r.method, spacings.join(", "));
            chart.series.push(Series { name: format!("{name} m"), points: points.clone(), mark: Mark::LinePoints });
            overview.series.push(Series { name: format!("{case} {}", r.method), points, mark: Mark::LinePoints });
            let spacing: Vec<(f64, f64)> = resolution.iter().map(|p| (p.particle_spacing, p.error)).collect();
            let order = crate::metrics::observed_order(&spacing);
            convergence.series.push(Series {
                name: format!("{case} {} (order {order:.2})", r.method),
                points: spacing.iter().map(|&(h, e)| log_point(h, e)).collect(),
                mark: Mark::LinePoints,
            });
        }
        let peers: Vec<&PeerPoint> = runs.iter().flat_map(|r| &r.peers).collect();
        if !peers.is_empty() {
            let mut seen = Vec::new();
            for p in peers {
                if seen.contains(&&p.label) {
                    continue;
                }
                seen.push(&p.label);
                chart.series.push(Series {
                    name: format!("{} ({} thread)", p.label, p.threads),
                    points: vec![log_point(p.wall_seconds_per_simulated_second, p.error)],
                    mark: Mark::Points,
                });
            }
        }
        let mut lines = Vec::new();
        if !all_points.is_empty() {
            let front = pareto_front(&all_points);
            chart.series.push(Series {
                name: "Pareto front (ours)".into(),
                points: front.iter().map(|&(c, e)| log_point(c, e)).collect(),
                mark: Mark::LinePoints,
            });
            let stem = format!("accuracy_cost_{case}");
            write_chart(dir, &stem, &chart, CHART_SIZE)?;
            lines.push(format!("![{case}: accuracy against cost]({stem}.png)"));
        }
        // The case's own charts: each key once, the series of all its records.
        let mut keys: Vec<&str> = runs.iter().flat_map(|r| r.figures.iter().map(|f| f.key.as_str())).collect();
        keys.sort();
        keys.dedup();
        for key in keys {
            let mut chart = Chart::default();
            for f in runs.iter().flat_map(|r| r.figures.iter().filter(|f| f.key == key)) {
                chart.title.clone_from(&f.title);
                chart.x_label.clone_from(&f.x_label);
                chart.y_label.clone_from(&f.y_label);
                for s in &f.series {
                    if !chart.series.iter().any(|t| t.name == s.name) {
                        chart.series.push(s.clone());
                    }
                }
            }
            let stem = format!("{case}_{key}");
            write_chart(dir, &stem, &chart, CHART_SIZE)?;
            lines.push(format!("![{}]({stem}.png)", chart.title));
        }
        if !lines.is_empty() {
            let _ = writeln!(case_sections, "\n### {case}\n");
            for l in lines {
                let _ = writeln!(case_sections, "{l}\n");
            }
        }
    }
    if !overview.series.is_empty() {
        write_chart(dir, "accuracy_cost", &overview, CHART_SIZE)?;
        write_chart(dir, "convergence", &convergence, CHART_SIZE)?;
        let _ = writeln!(
            md,
            "\n## Accuracy against cost\n\nEach case's accuracy metric (in `validation.json`, \
             `accuracy_metric`) at each spacing of its study, against the wall time per simulated \
             second of the runs it comes from; per case, the Pareto front of both methods and, where \
             measured, other codes on the same problem. SVG beside each PNG.\n\n\
             ![accuracy against cost](accuracy_cost.png)\n\n## Convergence\n\n\
             The fitted order is the least-squares slope of log error against log spacing.\n\n\
             ![convergence](convergence.png)"
        );
    }
    if !case_sections.is_empty() {
        let _ = writeln!(md, "\n## Charts by case\n{case_sections}");
    }
    Ok(md)
}

/// The machine the report was made on: CPU model, cores, the threads each run had, OS.
fn machine(records: &[Record]) -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mut threads: Vec<usize> = records.iter().map(|r| r.threads).filter(|&t| t > 0).collect();
    threads.sort_unstable();
    threads.dedup();
    let threads = match threads.as_slice() {
        [] => format!("{} rayon threads", rayon::current_num_threads()),
        [one] => format!("{one} rayon thread{} per run", if *one == 1 { "" } else { "s" }),
        several => {
            format!("{} rayon threads per run", several.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(" or "))
        }
    };
    format!("{cpu}, {cores} cores available, {threads}, {} {}", std::env::consts::OS, std::env::consts::ARCH)
}

/// For each case run with more than one method: its metrics side by side.
fn write_method_comparison(md: &mut String, records: &[Record]) {
    let mut cases: Vec<&str> = records.iter().map(|r| r.case.as_str()).collect();
    cases.dedup();
    for case in cases {
        let runs: Vec<&Record> = records.iter().filter(|r| r.case == case && r.status == Status::Evaluated).collect();
        if runs.len() < 2 {
            continue;
        }
        let _ = writeln!(md, "\n## {case}: methods side by side\n");
        let _ = write!(md, "| metric |");
        for r in &runs {
            let _ = write!(md, " {} |", r.method);
        }
        let _ = write!(md, "\n|---|");
        for _ in &runs {
            let _ = write!(md, "---|");
        }
        let _ = writeln!(md);
        let mut names: Vec<&String> = runs.iter().flat_map(|r| r.metrics.keys()).collect();
        names.sort();
        names.dedup();
        for name in names {
            let _ = write!(md, "| {name} |");
            for r in &runs {
                match r.metrics.get(name) {
                    Some(v) => {
                        let _ = write!(md, " {v:.4} |");
                    }
                    None => {
                        let _ = write!(md, " |");
                    }
                }
            }
            let _ = writeln!(md);
        }
        let _ = write!(md, "| wall [s] |");
        for r in &runs {
            let _ = write!(md, " {:.1} |", r.wall_seconds);
        }
        let _ = writeln!(md);
    }
}

/// The summary of `validation.md`: the counts by verdict, and each record that needs a reader's
/// eye: out of tolerance (each metric with its figure), reported without any tolerance, or with
/// an error that rises with refinement.
fn write_summary(md: &mut String, records: &[Record]) {
    let count = |v: Verdict| records.iter().filter(|r| r.verdict() == v).count();
    let _ = writeln!(
        md,
        "\n## Summary\n\n{} passed, {} failed, {} reported without a tolerance (not counted as passed), {} \
         reference missing, {} not run in this quick validation.\n",
        count(Verdict::Passed),
        count(Verdict::Failed),
        count(Verdict::Reported),
        count(Verdict::ReferenceMissing),
        count(Verdict::NotRun)
    );
    let outcomes: Vec<bool> = records
        .iter()
        .filter(|r| r.status == Status::Evaluated)
        .flat_map(|r| r.target_outcomes().into_iter().map(|o| o.3))
        .collect();
    if !outcomes.is_empty() {
        let met = outcomes.iter().filter(|m| **m).count();
        let _ = writeln!(
            md,
            "Targets (the project's, beside the tolerances): {met} of {} met; each one missed is listed below.\n",
            outcomes.len()
        );
    }
    for r in records {
        let name = format!("{} ({})", r.case, r.method);
        if r.verdict() == Verdict::Failed {
            for (metric, tol) in &r.tolerances {
                let value = r.metrics.get(metric).copied().unwrap_or(f64::NAN);
                if !(value.is_finite() && value <= *tol) {
                    let _ = writeln!(md, "- **{name}: {metric} = {value:.4}, tolerance {tol}**");
                }
            }
            if r.status == Status::Diverged {
                let _ = writeln!(md, "- **{name}: diverged**");
            }
        }
        if r.verdict() == Verdict::Reported {
            let _ = writeln!(md, "- {name}: reported only, no tolerance judges it");
        }
        if r.status == Status::Evaluated {
            for (metric, target, value, met) in r.target_outcomes() {
                if !met {
                    let _ = writeln!(md, "- {name}: target missed: {metric} = {value:.4}, target {target}");
                }
            }
        }
        let order = r.observed_order();
        if order < 0.0 {
            let metric = r.accuracy_metric.as_deref().unwrap_or("its metric");
            let _ = writeln!(md, "- **{name}: {metric} rises with refinement (observed order {order:.2})**");
        }
    }
}

/// Writes `validation.json` (the records) and `validation.md` (a table per case).
pub fn write_reports(dir: &Path, records: &[Record]) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join("validation.json"), serde_json::to_vec_pretty(records)?)?;
    std::fs::write(dir.join(ACCURACY_FILE), serde_json::to_vec_pretty(&accuracy_summary(records))?)?;
    let mut md = String::from("# Silt validation report\n\n");
    let _ = writeln!(
        md,
        "Machine: {}. Wall times are of this machine and thread count; other codes' points \
         (where shown) were measured on one thread of a machine of the same kind.\n",
        machine(records)
    );
    let _ = writeln!(md, "| case | method | l0 [m] | particles | steps | wall [s] | status | passed |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    for r in records {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.1} | {:?} | {} |",
            r.case,
            r.method,
            r.particle_spacing,
            r.n_particles,
            r.n_steps,
            r.wall_seconds,
            r.status,
            match r.verdict() {
                Verdict::Passed => "yes",
                Verdict::Reported => "reported (no tolerance)",
                Verdict::Failed | Verdict::ReferenceMissing => "**no**",
                Verdict::NotRun => "not run (quick)",
            }
        );
    }
    write_summary(&mut md, records);
    write_method_comparison(&mut md, records);
    md.push_str(&write_charts(dir, records)?);
    for r in records {
        let _ =
            writeln!(md, "\n## {} ({})\n\n| metric | value | tolerance | ok |\n|---|---|---|---|", r.case, r.method);
        for (name, value) in &r.metrics {
            match r.tolerances.get(name) {
                Some(tol) => {
                    let ok = value.is_finite() && value <= tol;
                    let target = r.targets.get(name).map_or(String::new(), |t| format!("; {}", t.describe(*value)));
                    let _ =
                        writeln!(md, "| {name} | {value:.4} | {tol}{target} | {} |", if ok { "yes" } else { "**no**" });
                }
                None => match r.targets.get(name) {
                    Some(target) => {
                        let _ = writeln!(md, "| {name} | {value:.4} | (reported) | {} |", target.describe(*value));
                    }
                    None => {
                        let _ = writeln!(md, "| {name} | {value:.4} | (reported) | |");
                    }
                },
            }
        }
        if let (Some(target), false) = (r.targets.get("observed_order"), r.resolution.is_empty()) {
            let order = r.observed_order();
            let _ = writeln!(md, "| observed_order | {order:.4} | (reported) | {} |", target.describe(order));
        }
        if let Some(note) = &r.note {
            let _ = writeln!(md, "\nNote: {note}");
        }
    }
    std::fs::write(dir.join("validation.md"), md)
}

#[cfg(test)]
mod accuracy_tests {
    use super::*;

    fn entry(case: &str, points: Vec<(f64, f64, f64)>) -> AccuracyEntry {
        AccuracyEntry {
            case: case.to_string(),
            method: Method::Wc,
            rheologies: vec!["Newtonian".to_string(), "μ(I)".to_string()],
            length_scale: Some(0.5),
            metric: "probe0_pressure_rel_error".to_string(),
            tolerance: None,
            points,
        }
    }

    /// The summary reads back as written.
    #[test]
    fn the_accuracy_summary_round_trips() {
        let mut entries = vec![entry("two_layer_rest", vec![(0.025, 0.013, 0.49), (0.05, 0.0123456789012345, 3.0e-7)])];
        entries.push(AccuracyEntry { tolerance: Some(0.02), length_scale: None, ..entry("hydrostatic", Vec::new()) });
        let text = serde_json::to_vec_pretty(&entries).unwrap();
        let back: Vec<AccuracyEntry> = serde_json::from_slice(&text).unwrap();
        assert_eq!(back, entries);
        // A value that is not finite is written as null and reads back as NaN.
        let text = serde_json::to_string(&[entry("dam_break", vec![(0.1, f64::NAN, 1.0)])]).unwrap();
        assert!(text.contains("[0.1,null,1.0]"), "{text}");
        let back: Vec<AccuracyEntry> = serde_json::from_str(&text).unwrap();
        assert!(back[0].points[0].1.is_nan() && back[0].points[0].2 == 1.0);
    }

    /// The repository's summary reads, entry by entry as its JSON has them.
    #[test]
    fn the_committed_accuracy_summary_reads() {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../validation").join(ACCURACY_FILE);
        let text = std::fs::read_to_string(&file).unwrap();
        let entries: Vec<AccuracyEntry> = serde_json::from_str(&text).unwrap();
        let untyped: Vec<serde_json::Value> = serde_json::from_str(&text).unwrap();
        assert!(!entries.is_empty());
        assert_eq!(entries.len(), untyped.len());
        for (typed, raw) in entries.iter().zip(&untyped) {
            assert_eq!(Some(typed.case.as_str()), raw["case"].as_str());
            assert_eq!(typed.tolerance, raw["tolerance"].as_f64());
            assert_eq!(typed.points.len(), raw["points"].as_array().unwrap().len());
        }
        // Written again, it is the same file.
        let again = serde_json::to_string_pretty(&entries).unwrap();
        assert_eq!(again.trim_end(), text.trim_end());
    }
}

#[cfg(test)]
mod summary_tests {
    use super::*;

    fn record(case: &str, tolerances: &[(&str, f64)], metrics: &[(&str, f64)], errors: &[(f64, f64)]) -> Record {
        let own = |pairs: &[(&str, f64)]| pairs.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        let metrics: BTreeMap<String, f64> = own(metrics);
        let tolerances: BTreeMap<String, f64> = own(tolerances);
        let passed = tolerances.iter().all(|(k, t)| metrics.get(k).is_some_and(|v| v <= t));
        Record {
            case: case.to_string(),
            method: Method::Wc,
            particle_spacing: 0.01,
            n_particles: 10,
            n_fluid: 10,
            n_steps: 1,
            wall_seconds: 0.0,
            threads: 1,
            simulated_time: 1.0,
            metrics,
            tolerances,
            targets: BTreeMap::new(),
            accuracy_metric: Some("error".to_string()),
            resolution: errors
                .iter()
                .map(|&(h, e)| ResolutionPoint {
                    particle_spacing: h,
                    error: e,
                    wall_seconds: 1.0,
                    simulated_seconds: 1.0,
                    n_fluid: 10,
                })
                .collect(),
            peers: Vec::new(),
            rheologies: Vec::new(),
            length_scale: None,
            figures: Vec::new(),
            passed,
            status: Status::Evaluated,
            note: None,
        }
    }

    #[test]
    fn a_case_without_tolerance_is_reported_not_passed_and_rising_errors_are_marked() {
        let converging = record("poiseuille", &[("error", 0.05)], &[("error", 0.01)], &[(0.02, 0.04), (0.01, 0.01)]);
        let rising = record("dam_break", &[("error", 0.05)], &[("error", 0.04)], &[(0.02, 0.03), (0.01, 0.04)]);
        let untoleranced =
            record("lobovsky", &[("golden_deviation", 1.0)], &[("error", 0.3), ("golden_deviation", 0.0)], &[]);
        let failed = record("incline", &[("error", 0.05)], &[("error", 0.53)], &[]);
        assert_eq!(converging.verdict(), Verdict::Passed);
        assert!((converging.observed_order() - 2.0).abs() < 1e-12);
        assert_eq!(untoleranced.verdict(), Verdict::Reported);
        assert_eq!(failed.verdict(), Verdict::Failed);
        let mut md = String::new();
        write_summary(&mut md, &[converging, rising, untoleranced, failed]);
        assert!(md.contains("2 passed, 1 failed, 1 reported without a tolerance"), "{md}");
        assert!(md.contains("dam_break (wc): error rises with refinement (observed order -0.42)"), "{md}");
        assert!(md.contains("lobovsky (wc): reported only"), "{md}");
        assert!(md.contains("incline (wc): error = 0.5300, tolerance 0.05"), "{md}");
        assert!(!md.contains("poiseuille"), "{md}");
    }

    #[test]
    fn targets_are_counted_and_each_one_missed_is_listed() {
        let mut converging =
            record("poiseuille", &[("error", 0.05)], &[("error", 0.01)], &[(0.02, 0.04), (0.01, 0.01)]);
        converging.targets.insert("observed_order".to_string(), crate::Target::Min(1.0));
        converging.targets.insert("error".to_string(), crate::Target::Max(0.005));
        // A metric the record lacks (a variant that diverged) is missed; one of a spacing the
        // run did not have is left out.
        converging.targets.insert("slope26_error".to_string(), crate::Target::Max(0.05));
        converging.targets.insert("error_at_l0_0.001".to_string(), crate::Target::Max(0.05));
        let mut md = String::new();
        write_summary(&mut md, &[converging]);
        assert!(md.contains("1 of 3 met"), "{md}");
        assert!(md.contains("target missed: slope26_error = NaN"), "{md}");
        assert!(md.contains("poiseuille (wc): target missed: error = 0.0100, target ≤ 0.005"), "{md}");
        assert!(!md.contains("observed_order"), "{md}");
    }
}
