//! Stability maps: where each method stops working.
//!
//! Four sweeps, each a shipped scene with one parameter varied, run with each pressure method:
//!
//! - `time_step`: the CFL number C from 0.05 to 2 (the dam break). C is `cfl` in
//!   Δt ≤ C l0/(c0 + |u|max) under WC and `flow_cfl` in Δt ≤ C l0/|u|max under PPE; the
//!   body-force number and the PPE's start-up cap on Δt scale with it in the defaults'
//!   proportions (force 1.25 C), so that C sets the whole step.
//! - `sound_speed` (WC only): c0/|u|max from 3 to 40 (the dam break; |u|max = √(2 g 2a)).
//! - `density_ratio`: ρ_lower/ρ_upper from 1 to 3 of two layers at rest (`two_layer_rest`).
//! - `viscosity_cap`: the μ(I) cap η_max from 5 to 50,000 Pa·s (the granular collapse, a = 2).
//!
//! Each run is classified: `diverged` when the health checks stop it (the reason and the step
//! are kept), `noisy` when its final pressure noise exceeds [`NOISE_BOUND`], else `stable`. The
//! pressure noise is the RMS over fully supported fluid particles (n ≥ 0.97 n0) of the
//! difference between a particle's pressure and the kernel-weighted mean of its fluid neighbours',
//! over ρ g H of the scene: the checkerboard a smooth pressure field does not have.

use crate::ValidationError;
use serde::Serialize;
use silt_operators::Stencil;
use silt_particles::{Kind, NeighbourList, NeighbourSearch};
use silt_plot::{Chart, Mark, Series};
use silt_pressure::Method;
use silt_runner::RunStatus;
use silt_scene::Scene;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Final pressure noise (RMS of p − neighbour mean, over ρ g H) above which a run is `noisy`:
/// neighbours' pressures differing by the whole hydrostatic range. Measured on the quick dam
/// break at 0.4 s, both methods at their default steps sit at 0.4–0.6 (WC: a 0.2 % scatter of
/// n/n0 is 8 kPa through Tait's equation with c0 = 63 m/s), the quick hydrostatic tank far below.
pub const NOISE_BOUND: f64 = 1.0;

/// How a run of a sweep ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StabilityClass {
    /// Ran to the end with pressure noise within [`NOISE_BOUND`].
    Stable,
    /// Ran to the end with pressure noise above [`NOISE_BOUND`].
    Noisy,
    /// Stopped by a health check.
    Diverged,
}

/// How one run ended, classified.
#[derive(Clone, Debug, Serialize)]
pub struct Classified {
    /// Stable, noisy or diverged.
    pub class: StabilityClass,
    /// The health check that stopped a diverged run.
    pub reason: Option<String>,
    /// The step it failed at.
    pub failed_step: Option<u64>,
    /// The diagnosis in full.
    pub diagnosis: Option<String>,
    /// Final pressure noise (of the last good state when diverged), over ρ g H.
    pub pressure_noise: f64,
    /// Steps taken.
    pub n_steps: u64,
    /// Simulated time reached [s].
    pub simulated_time: f64,
    /// Wall time [s].
    pub wall_seconds: f64,
}

/// One run of a sweep: a row of `stability.json`.
#[derive(Clone, Debug, Serialize)]
pub struct StabilityRun {
    /// Sweep name.
    pub sweep: String,
    /// The swept parameter and its meaning.
    pub parameter: String,
    /// Its value.
    pub value: f64,
    /// Pressure method.
    pub method: Method,
    /// The outcome.
    #[serde(flatten)]
    pub outcome: Classified,
}

/// Runs `scene` (no frames, no checkpoints, no step taken again with a halved time step) into
/// `out_dir` and classifies it; `pressure_scale` is the ρ g H of the noise [Pa].
pub fn classify(
    scene: &Scene,
    scene_path: &Path,
    out_dir: &Path,
    pressure_scale: f64,
    progress: bool,
) -> Result<Classified, ValidationError> {
    // The map is of the scheme itself: a step that fails stops the run instead of being taken
    // again with half the time step.
    let mut scene = scene.clone();
    scene.health.max_step_halvings = 0;
    let (outcome, _) = crate::run_scene(&scene, scene_path, out_dir, progress, &crate::RunCost::default())?;
    let s = &outcome.summary;
    let noise = pressure_noise(&outcome.simulation, pressure_scale);
    let class = match s.status {
        RunStatus::Diverged => StabilityClass::Diverged,
        _ if noise.is_nan() || noise > NOISE_BOUND => StabilityClass::Noisy,
        _ => StabilityClass::Stable,
    };
    Ok(Classified {
        class,
        reason: s.diagnosis.as_ref().map(|d| format!("{:?}", d.reason)),
        failed_step: s.diagnosis.as_ref().map(|d| d.step),
        diagnosis: s.diagnosis.as_ref().map(|d| d.to_string()),
        pressure_noise: noise,
        n_steps: s.n_steps,
        simulated_time: s.simulated_time,
        wall_seconds: s.wall_seconds,
    })
}

/// What to sweep and how.
struct Sweep {
    name: &'static str,
    parameter: &'static str,
    scene: &'static str,
    /// (spacing [m], end time [s]) quick and full.
    quick: (f64, f64),
    full: (f64, f64),
    values_quick: &'static [f64],
    values_full: &'static [f64],
    methods: &'static [Method],
    /// The pressure scale ρ g H of the noise [Pa].
    pressure_scale: f64,
    log_axis: bool,
    apply: fn(&mut Scene, f64),
}

fn sweeps() -> Vec<Sweep> {
    vec![
        Sweep {
            name: "time_step",
            parameter: "CFL number C (WC: cfl, PPE: flow_cfl)",
            scene: "cases/dam_break.ron",
            quick: (0.05, 0.4),
            full: (0.02, 1.0),
            values_quick: &[0.05, 0.2, 0.5, 1.0, 2.0],
            values_full: &[0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0],
            methods: &Method::ALL,
            pressure_scale: 1000.0 * 9.81 * 2.0,
            log_axis: true,
            apply: |scene, c| {
                let method = scene.method();
                let ts = &mut scene.time_step;
                // Under PPE the derived cap at rest is a speed floor, which scales with C.
                if method == Method::Wc {
                    ts.cfl = c;
                } else {
                    ts.flow_cfl = c;
                }
                ts.force = 1.25 * c;
            },
        },
        Sweep {
            name: "sound_speed",
            parameter: "sound speed ratio c0/|u|max (|u|max = √(2g·2a) = 6.26 m/s)",
            scene: "cases/dam_break.ron",
            quick: (0.05, 0.4),
            full: (0.02, 1.0),
            values_quick: &[3.0, 5.0, 10.0, 20.0, 40.0],
            values_full: &[3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 40.0],
            methods: &[Method::Wc],
            pressure_scale: 1000.0 * 9.81 * 2.0,
            log_axis: true,
            apply: |scene, ratio| {
                if let silt_pressure::PressureScheme::WeaklyCompressible(wc) = &mut scene.pressure {
                    wc.sound_speed = silt_pressure::SoundSpeed::Given(ratio * (2.0 * 9.81 * 2.0f64).sqrt());
                }
            },
        },
        Sweep {
            name: "density_ratio",
            parameter: "density ratio ρ_lower/ρ_upper of two layers at rest",
            scene: "cases/two_layer_rest.ron",
            quick: (0.05, 1.0),
            full: (0.02, 2.0),
            values_quick: &[1.0, 1.5, 2.0, 2.5, 3.0],
            values_full: &[1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0],
            methods: &Method::ALL,
            pressure_scale: 1000.0 * 9.81 * 0.5,
            log_axis: false,
            apply: |scene, ratio| {
                let upper = scene.fluids.iter().find(|f| f.name == "water").map_or(1000.0, |f| f.density);
                for f in scene.fluids.iter_mut().filter(|f| f.name != "water") {
                    f.density = ratio * upper;
                }
            },
        },
        Sweep {
            name: "viscosity_cap",
            parameter: "μ(I) viscosity cap η_max [Pa·s]",
            scene: "cases/granular_collapse.ron",
            quick: (0.01, 0.5),
            full: (0.005, 1.5),
            values_quick: &[5.0, 50.0, 500.0, 5000.0, 50000.0],
            values_full: &[5.0, 15.0, 50.0, 150.0, 500.0, 1500.0, 5000.0, 15000.0, 50000.0],
            methods: &Method::ALL,
            pressure_scale: 1500.0 * 9.81 * 0.2,
            log_axis: true,
            apply: |scene, cap| {
                for f in &mut scene.fluids {
                    if let silt_rheology::Material::MuI(m) = &mut f.rheology {
                        m.max_viscosity = cap;
                    }
                }
            },
        },
    ]
}

/// Options of [`run_stability`].
#[derive(Clone, Debug)]
pub struct StabilityOptions {
    /// Workspace root (holds `cases/`).
    pub root: PathBuf,
    /// Coarse, short runs and five values per sweep.
    pub quick: bool,
    /// Report directory; runs go to `<report>/runs/<sweep>_<method>_<value>`.
    pub report_dir: PathBuf,
    /// Progress bars.
    pub progress: bool,
    /// Only the sweeps with these names (all when empty).
    pub only: Vec<String>,
}

/// The pressure noise of `sim` over `pressure_scale` (see the module docs).
pub fn pressure_noise(sim: &silt_coupling::Simulation, pressure_scale: f64) -> f64 {
    let p = &sim.particles;
    let reference = sim.reference();
    if p.is_empty() {
        return f64::NAN;
    }
    // The domain box, not the particles' extent: a diverged state may hold a particle far away
    // (it is then binned at the border and meets no one). Periodic along x as the run was.
    let (lo, hi) = sim.params().domain;
    let pad = silt_math::Vec2::repeat(reference.influence_radius);
    let mut search = if sim.params().periodic_x {
        NeighbourSearch::periodic_x(
            silt_math::Vec2::new(lo.x, lo.y - pad.y),
            silt_math::Vec2::new(hi.x, hi.y + pad.y),
            reference.influence_radius,
        )
    } else {
        NeighbourSearch::new(lo - pad, hi + pad, reference.influence_radius)
    };
    let mut list = NeighbourList::new();
    search.build(&p.position, &mut list);
    let stencil = Stencil { neighbours: &list, positions: &p.position, weight: sim.weight(), reference };
    let usable = |i: usize| p.kind[i] == Kind::Fluid && p.pressure[i].is_finite();
    let (mut sum, mut count) = (0.0, 0usize);
    for i in (0..p.len()).filter(|&i| usable(i) && p.number_density[i] >= 0.97 * reference.n0) {
        // Fluid neighbours only: wall particles carry a boundary pressure of their own.
        let (mut weighted, mut total) = (0.0, 0.0);
        stencil.for_each_pair(i, |j, _, _, w| {
            if usable(j) {
                weighted += w * p.pressure[j];
                total += w;
            }
        });
        if total > 0.0 {
            let d = p.pressure[i] - weighted / total;
            sum += d * d;
            count += 1;
        }
    }
    if count == 0 { f64::NAN } else { (sum / count as f64).sqrt() / pressure_scale }
}

/// Runs every sweep with every method.
pub fn run_stability(options: &StabilityOptions) -> Result<Vec<StabilityRun>, ValidationError> {
    let mut runs = Vec::new();
    for sweep in sweeps().into_iter().filter(|s| options.only.is_empty() || options.only.iter().any(|o| o == s.name)) {
        let path = options.root.join(sweep.scene);
        let base = silt_scene::load(&path)?;
        let (spacing, end_time) = if options.quick { sweep.quick } else { sweep.full };
        let values = if options.quick { sweep.values_quick } else { sweep.values_full };
        for &method in sweep.methods {
            for &value in values {
                let mut scene = base.with_particle_spacing(spacing);
                scene.end_time = end_time;
                if sweep.name == "viscosity_cap" {
                    // The a = 2 column of the collapse check: twice as high as wide.
                    if let Some(silt_geometry::Shape::Box { min, max }) =
                        scene.regions.first_mut().map(|r| &mut r.shape)
                    {
                        max.1 = min.1 + 2.0 * (max.0 - min.0);
                    }
                }
                scene = scene.with_pressure_method(method).map_err(|e| crate::scene_error(&path, e))?;
                (sweep.apply)(&mut scene, value);
                let out_dir = options.report_dir.join("runs").join(format!("{}_{method}_{value}", sweep.name));
                let outcome = classify(&scene, &path, &out_dir, sweep.pressure_scale, options.progress)?;
                let run = StabilityRun {
                    sweep: sweep.name.to_string(),
                    parameter: sweep.parameter.to_string(),
                    value,
                    method,
                    outcome,
                };
                let o = &run.outcome;
                eprintln!(
                    "stability: {} {method} {value}: {:?}{}, noise {:.4}, {} steps, {:.1} s",
                    sweep.name,
                    o.class,
                    o.reason
                        .as_ref()
                        .map(|r| format!(" ({r} at step {})", o.failed_step.unwrap_or(0)))
                        .unwrap_or_default(),
                    o.pressure_noise,
                    o.n_steps,
                    o.wall_seconds
                );
                runs.push(run);
            }
        }
    }
    Ok(runs)
}

/// Writes `stability.json`, `stability.md` and one map per sweep (`stability_<sweep>.png/.svg`).
pub fn write_stability_report(dir: &Path, runs: &[StabilityRun]) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join("stability.json"), serde_json::to_vec_pretty(runs)?)?;
    let mut md = String::from("# Silt stability maps\n\n");
    let _ = writeln!(
        md,
        "Each run is `diverged` when a health check stopped it (reason and step below), `noisy` when \
         its final pressure noise (RMS of p − the kernel-weighted neighbour mean over fully \
         supported fluid particles, over ρ g H) exceeds {NOISE_BOUND}, else `stable`. Maps: x the \
         swept parameter, y the pressure noise (log₁₀); a diverged run is drawn at the noise of its \
         last good state.\n"
    );
    let mut names: Vec<&str> = runs.iter().map(|r| r.sweep.as_str()).collect();
    names.dedup();
    for name in names {
        let of_sweep: Vec<&StabilityRun> = runs.iter().filter(|r| r.sweep == name).collect();
        let parameter = of_sweep.first().map_or("", |r| r.parameter.as_str());
        let log_axis = sweeps().iter().find(|s| s.name == name).is_none_or(|s| s.log_axis);
        let x = |v: f64| if log_axis { v.log10() } else { v };
        let mut chart = Chart {
            title: format!("Stability: {name}"),
            x_label: if log_axis { format!("log₁₀ {parameter}") } else { parameter.to_string() },
            y_label: "log₁₀ pressure noise / ρgH".into(),
            ..Chart::default()
        };
        let mut methods: Vec<Method> = of_sweep.iter().map(|r| r.method).collect();
        methods.dedup();
        for method in &methods {
            for class in [StabilityClass::Stable, StabilityClass::Noisy, StabilityClass::Diverged] {
                let points: Vec<(f64, f64)> = of_sweep
                    .iter()
                    .filter(|r| r.method == *method && r.outcome.class == class)
                    .map(|r| (x(r.value), r.outcome.pressure_noise.max(1e-6).log10()))
                    .collect();
                if !points.is_empty() {
                    chart.series.push(Series {
                        name: format!("{method} {class:?}").to_lowercase(),
                        points,
                        mark: Mark::Points,
                    });
                }
            }
        }
        let (lo, hi) = of_sweep
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| (a.min(x(r.value)), b.max(x(r.value))));
        chart.series.push(Series {
            name: format!("noise bound {NOISE_BOUND}"),
            points: vec![(lo, NOISE_BOUND.log10()), (hi, NOISE_BOUND.log10())],
            mark: Mark::Line,
        });
        crate::report::write_chart(dir, &format!("stability_{name}"), &chart, (900, 560))?;
        let _ = writeln!(md, "## {name}: {parameter}\n\n![{name}](stability_{name}.png)\n");
        let _ = writeln!(md, "| method | value | class | noise | steps | reason |\n|---|---|---|---|---|---|");
        for r in &of_sweep {
            let _ = writeln!(
                md,
                "| {} | {} | {:?} | {:.4} | {} | {} |",
                r.method,
                r.value,
                r.outcome.class,
                r.outcome.pressure_noise,
                r.outcome.n_steps,
                r.outcome.diagnosis.as_deref().unwrap_or("")
            );
        }
        let _ = writeln!(md);
    }
    std::fs::write(dir.join("stability.md"), md)
}
