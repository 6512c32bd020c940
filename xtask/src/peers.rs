//! `cargo xtask bench --peers`: the dam break of `cases/dam_break.ron` (1 m × 2 m column, 4 m
//! tank, 1 s) with Silt's methods and the DFSPH peers, one thread each, in one invocation, so that
//! the ratios are measured under the same machine load.
//!
//! - salva2d 0.11 (DFSPH): the `peers` binary of silt-benches, built here with its `peers`
//!   feature (the tests and CI never compile it);
//! - SPlisHSPlasH 2.19 (DFSPH), when Python's `pysplishsplash` imports: the script and scene in
//!   `benches/peers/`;
//! - Silt: the validation case `dam_break` at the same spacing, in a one-thread rayon pool.
//!
//! Every front is scored by the same code (`DamBreak::score_front`): the leading edge of the water
//! connected along the floor, its speed dZ/dT over T ∈ [1.5, 3] against Martin & Moyce's. The
//! peers' rows go to `validation/dam_break/peers_measured.csv` with the date and machine: the
//! accuracy–cost chart of the validation report reads its peer points from there.

use silt_pressure::Method;
use silt_validation::{Check, ValidateOptions};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};

/// The peers' measured points, read by `validation/dam_break/case.ron`.
const PEERS_FILE: &str = "validation/dam_break/peers_measured.csv";
/// Where SPlisHSPlasH's script and scene live.
const SPLISHSPLASH_SCRIPT: &str = "benches/peers/splishsplash_dam_break.py";
/// The library some `pysplishsplash` wheels need preloaded to import.
const GL_DISPATCH: &str = "/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0";

/// One solver's run at one spacing.
#[derive(Clone, Debug)]
struct Row {
    solver: String,
    version: String,
    scheme: String,
    spacing: f64,
    fluid_particles: usize,
    steps: u64,
    simulated_time: f64,
    wall_seconds: f64,
    /// Silt's own row (not a peer).
    silt: bool,
    metrics: BTreeMap<String, f64>,
}

impl Row {
    fn wall_per_simulated(&self) -> f64 {
        self.wall_seconds / self.simulated_time
    }
    fn metric(&self, name: &str) -> f64 {
        self.metrics.get(name).copied().unwrap_or(f64::NAN)
    }
}

/// What a peer script prints: one JSON object.
#[derive(serde::Deserialize)]
struct PeerOutput {
    solver: String,
    version: String,
    scheme: String,
    fluid_particles: usize,
    steps: u64,
    simulated_time_s: f64,
    wall_seconds: f64,
    /// (t [s], front x [m]).
    front: Vec<(f64, f64)>,
}

/// Runs the comparison; see the module docs.
pub fn run(root: &Path, sim_time: f64, spacings: Vec<f64>, methods: Vec<Method>) -> ExitCode {
    match compare(root, sim_time, spacings, methods) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn compare(root: &Path, sim_time: f64, spacings: Vec<f64>, methods: Vec<Method>) -> Result<(), String> {
    let spacings = if spacings.is_empty() { vec![0.02, 0.01] } else { spacings };
    let methods = if methods.is_empty() { Method::ALL.to_vec() } else { methods };
    if sim_time < 0.7 {
        return Err(format!("--sim-time {sim_time}: the front speed is fitted up to t ≈ 0.68 s; give at least 0.7"));
    }
    let spec = silt_validation::load_case(root, "dam_break").map_err(|e| e.to_string())?;
    let Check::DamBreak(check) = &spec.check else {
        return Err("validation/dam_break/case.ron: the check is not DamBreak".into());
    };
    let case_dir = root.join("validation").join("dam_break");
    let gravity = 9.81;
    let salva = build_salva(root)?;
    let splishsplash = splishsplash_environment(root);
    if let Err(why) = &splishsplash {
        eprintln!("peers: SPlisHSPlasH left out: {why}");
    }
    let score = |output: PeerOutput, spacing: f64| -> Result<Row, String> {
        let (time, front): (Vec<f64>, Vec<f64>) = output.front.iter().copied().unzip();
        let metrics = check.score_front(&case_dir, gravity, &time, &front).map_err(|e| e.to_string())?;
        Ok(Row {
            solver: output.solver,
            version: output.version,
            scheme: output.scheme,
            spacing,
            fluid_particles: output.fluid_particles,
            steps: output.steps,
            simulated_time: output.simulated_time_s,
            wall_seconds: output.wall_seconds,
            silt: false,
            metrics,
        })
    };
    let mut rows = Vec::new();
    let mut failed = Vec::new();
    for &spacing in &spacings {
        let arguments = [format!("{spacing}"), format!("{sim_time}")];
        eprintln!("peers: salva2d DFSPH, l0 = {spacing} m");
        let mut command = Command::new(&salva);
        command.args(&arguments);
        rows.push(score(run_peer(command)?, spacing)?);
        if let Ok((python, preload)) = &splishsplash {
            eprintln!("peers: SPlisHSPlasH DFSPH, l0 = {spacing} m");
            let mut command = Command::new(python);
            command.arg(root.join(SPLISHSPLASH_SCRIPT)).args(&arguments).env("OMP_NUM_THREADS", "1");
            if let Some(library) = preload {
                command.env("LD_PRELOAD", library);
            }
            // An optional peer: a failed run is reported and left out, not the end of the bench.
            match run_peer(command).and_then(|output| score(output, spacing)) {
                Ok(row) => rows.push(row),
                Err(e) => eprintln!("peers: SPlisHSPlasH at l0 = {spacing} m left out: {e}"),
            }
        }
        for &method in &methods {
            eprintln!("peers: Silt {method}, l0 = {spacing} m, one thread");
            // A Silt run that stops early is reported at the end; the rows measured so far
            // (the peers' above all, minutes each) are still printed and written.
            match run_silt(root, method, spacing, sim_time) {
                Ok(row) => rows.push(row),
                Err(e) => {
                    eprintln!("peers: {e}");
                    failed.push(e);
                }
            }
        }
    }
    print_table(&rows);
    let peers: Vec<&Row> = rows.iter().filter(|r| !r.silt).collect();
    let path = root.join(PEERS_FILE);
    write_peers(&path, &peers)?;
    println!("peers' points of the accuracy–cost chart: {}", path.display());
    if failed.is_empty() { Ok(()) } else { Err(failed.join("; ")) }
}

/// Builds the salva2d runner (its compile time is not counted) and returns its path.
fn build_salva(root: &Path) -> Result<PathBuf, String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .current_dir(root)
        .args(["build", "--release", "-p", "silt-benches", "--features", "peers", "--bin", "peers"])
        .status()
        .map_err(|e| format!("cannot run cargo: {e}"))?;
    if !status.success() {
        return Err(format!("building the salva2d runner failed ({status})"));
    }
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    Ok(target.join("release").join("peers"))
}

/// Python with `pysplishsplash` importable, and the library to preload if the import needs it.
fn splishsplash_environment(root: &Path) -> Result<(String, Option<String>), String> {
    if !root.join(SPLISHSPLASH_SCRIPT).is_file() {
        return Err(format!("{SPLISHSPLASH_SCRIPT} is missing"));
    }
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let imports = |preload: Option<&str>| {
        let mut command = Command::new(&python);
        command.args(["-c", "import pysplishsplash"]).stdout(Stdio::null()).stderr(Stdio::null());
        if let Some(library) = preload {
            command.env("LD_PRELOAD", library);
        }
        command.status().is_ok_and(|s| s.success())
    };
    if imports(None) {
        return Ok((python, None));
    }
    if Path::new(GL_DISPATCH).is_file() && imports(Some(GL_DISPATCH)) {
        return Ok((python, Some(GL_DISPATCH.to_string())));
    }
    Err(format!("`{python} -c \"import pysplishsplash\"` fails (install it with `pip install pysplishsplash==2.19.0`)"))
}

/// Runs a peer to its end and reads the JSON object it prints.
fn run_peer(mut command: Command) -> Result<PeerOutput, String> {
    let output = command.stderr(Stdio::inherit()).output().map_err(|e| format!("cannot start {command:?}: {e}"))?;
    if !output.status.success() {
        return Err(format!("{command:?} failed ({})", output.status));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let line = text.lines().rev().find(|l| l.trim_start().starts_with('{')).unwrap_or("");
    serde_json::from_str(line).map_err(|e| format!("{command:?}: unreadable output ({e})"))
}

/// Silt's dam break at `spacing` to `sim_time` with `method`, in a one-thread pool.
fn run_silt(root: &Path, method: Method, spacing: f64, sim_time: f64) -> Result<Row, String> {
    let options = ValidateOptions {
        root: root.to_path_buf(),
        quick: false,
        report_dir: root.join("target").join("bench_peers"),
        progress: true,
        particle_spacing: Some(spacing),
        bless: false,
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().map_err(|e| e.to_string())?;
    let record = pool
        .install(|| silt_validation::run_case_until("dam_break", Some(method), Some(sim_time), &options))
        .map_err(|e| e.to_string())?;
    // A run that did not reach the end is no point of the comparison: its few steps would read
    // as a speed-up.
    if record.status != silt_validation::Status::Evaluated {
        let why = record.note.as_deref().unwrap_or("no diagnosis");
        return Err(format!(
            "Silt {method} at l0 = {spacing} m did not run to t = {sim_time} s ({:?} at t = {:.4} s after {} steps): {why}",
            record.status, record.simulated_time, record.n_steps
        ));
    }
    Ok(Row {
        solver: "Silt".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        scheme: method.name().to_uppercase(),
        spacing,
        fluid_particles: record.n_fluid,
        steps: record.n_steps,
        simulated_time: record.simulated_time,
        wall_seconds: record.wall_seconds,
        silt: true,
        metrics: record.metrics,
    })
}

fn print_table(rows: &[Row]) {
    println!(
        "\n{:<14} {:<7} {:>6} {:>7} {:>7} {:>11} {:>12} {:>12} {:>14}",
        "solver", "scheme", "l0 [m]", "fluid", "steps", "wall s per", "front speed", "front mean", "Silt / faster"
    );
    println!(
        "{:<14} {:<7} {:>6} {:>7} {:>7} {:>11} {:>12} {:>12} {:>14}",
        "", "", "", "", "", "sim. s", "(signed)", "(rel.)", "peer (wall)"
    );
    for row in rows {
        let fastest_peer = rows
            .iter()
            .filter(|p| !p.silt && p.spacing == row.spacing)
            .map(Row::wall_per_simulated)
            .fold(f64::INFINITY, f64::min);
        let ratio = if row.silt && fastest_peer.is_finite() {
            format!("{:.2}", row.wall_per_simulated() / fastest_peer)
        } else {
            "-".into()
        };
        println!(
            "{:<14} {:<7} {:>6} {:>7} {:>7} {:>11.1} {:>11.1}% {:>11.1}% {:>14}",
            row.solver,
            row.scheme,
            row.spacing,
            row.fluid_particles,
            row.steps,
            row.wall_per_simulated(),
            100.0 * row.metric("front_speed_signed_error"),
            100.0 * row.metric("front_mean_rel_error"),
            ratio
        );
    }
    println!(
        "(one thread each; front speed: dZ/dT over T ∈ [1.5, 3] against Martin & Moyce's, the front the leading edge of the water on the floor)"
    );
}

/// The machine, as a reader of the chart needs it: CPU model and core count.
fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{model}, {cores} cores")
}

/// Writes the peers' rows, keeping the rows of other spacings or solvers from an earlier run
/// (each row carries its own date).
fn write_peers(path: &Path, peers: &[&Row]) -> Result<(), String> {
    const HEADER: &str = "solver,version,scheme,spacing_m,fluid_particles,steps,mean_dt_s,wall_s_per_sim_s,\
front_mean_rel_error,front_mean_signed_error,front_speed_rel_error,front_speed_signed_error,threads,date,machine";
    let date = jiff::Timestamp::now().strftime("%Y-%m-%d").to_string();
    let machine = machine().replace(',', ";");
    let mut lines: Vec<(String, String, String)> = Vec::new();
    for row in peers {
        let mut line = String::new();
        let _ = write!(
            line,
            "{},{},{},{},{},{},{:.3e},{:.2},{:.4},{:.4},{:.4},{:.4},1,{date},{machine}",
            row.solver,
            row.version,
            row.scheme,
            row.spacing,
            row.fluid_particles,
            row.steps,
            row.simulated_time / row.steps.max(1) as f64,
            row.wall_per_simulated(),
            row.metric("front_mean_rel_error"),
            row.metric("front_mean_signed_error"),
            row.metric("front_speed_rel_error"),
            row.metric("front_speed_signed_error"),
        );
        lines.push((row.solver.clone(), format!("{}", row.spacing), line));
    }
    if let Ok(old) = std::fs::read_to_string(path) {
        for line in old.lines().skip(1).filter(|l| !l.trim().is_empty()) {
            let fields: Vec<&str> = line.split(',').collect();
            let (Some(solver), Some(spacing)) = (fields.first(), fields.get(3)) else { continue };
            if !lines.iter().any(|(s, h, _)| s == solver && h == spacing) {
                lines.push((solver.to_string(), spacing.to_string(), line.to_string()));
            }
        }
    }
    lines.sort_by(|a, b| (&a.0, &a.1).cmp(&(&b.0, &b.1)));
    let mut text = format!("{HEADER}\n");
    for (_, _, line) in lines {
        text.push_str(&line);
        text.push('\n');
    }
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}
