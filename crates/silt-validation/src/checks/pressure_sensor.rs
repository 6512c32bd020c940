//! Wall pressure sensors and water-level gauges against measured time series (a dam break
//! hitting a wall, Lobovsky et al. 2014).

use super::shared::{line, sim};
use super::{CaseRun, CheckKind, Evaluation, Table};
use crate::{ValidationError, metrics};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Pressure probes and water-level probes against measured series, in `t √(g/H)` and
/// `p/(ρgH)` or `h/H`.
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct PressureSensor {
    /// Reference height H [m].
    pub height: f64,
    /// Density ρ [kg/m³].
    pub density: f64,
    /// Pressure sensors: each a pressure probe and its measured series.
    pub sensors: Vec<Gauge>,
    /// Water-level gauges: each a `WaterLevel` probe and its measured series (may be empty).
    #[serde(default)]
    pub water_levels: Vec<Gauge>,
}

/// One probe and its measured series.
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct Gauge {
    /// Prefix of the gauge's metrics (`sensor1`, `H2`, ...).
    pub label: String,
    /// Index of the probe in the scene.
    pub probe: usize,
    /// Measured series, relative to the workspace root (read in place).
    pub reference: PathBuf,
}

/// The pressure p/(ρgH) whose first crossing marks the surge's arrival at the sensor.
const ARRIVAL_LEVEL: f64 = 0.5;
/// The span of t √(g/H) after the arrival over which the pressure is averaged.
const AFTER_ARRIVAL: f64 = 0.5;

/// The surge's arrival (first p > 0.5 ρgH) and the time-averaged pressure over the half unit of
/// t √(g/H) after it, simulated and measured, with their relative errors: the impact's timing
/// and load, less sensitive than the peak to the spike of a single sample.
fn arrival_metrics(simulated: &[(f64, f64)], measured: &[(f64, f64)], mut insert: impl FnMut(&str, f64)) {
    let arrival = |s: &[(f64, f64)]| metrics::first_crossing(s, ARRIVAL_LEVEL).unwrap_or(f64::NAN);
    let (t_sim, t_ref) = (arrival(simulated), arrival(measured));
    let p_sim = metrics::time_average(simulated, t_sim, t_sim + AFTER_ARRIVAL);
    let p_ref = metrics::time_average(measured, t_ref, t_ref + AFTER_ARRIVAL);
    insert("arrival_time", t_sim);
    insert("reference_arrival_time", t_ref);
    insert("arrival_rel_error", (t_sim - t_ref).abs() / t_ref);
    insert("mean_pressure_after_arrival", p_sim);
    insert("reference_mean_pressure_after_arrival", p_ref);
    insert("mean_pressure_after_arrival_rel_error", (p_sim - p_ref).abs() / p_ref);
}

/// The peak p/(ρgH) and its time, simulated and measured, with their relative errors.
fn peak_metrics(simulated: &[(f64, f64)], measured: &[(f64, f64)], mut insert: impl FnMut(&str, f64)) {
    let (t_sim, p_sim) = metrics::peak(simulated);
    let (t_ref, p_ref) = metrics::peak(measured);
    insert("peak_pressure_ratio", p_sim);
    insert("peak_time", t_sim);
    insert("reference_peak_pressure_ratio", p_ref);
    insert("reference_peak_time", t_ref);
    insert("peak_pressure_rel_error", (p_sim - p_ref).abs() / p_ref);
    insert("peak_time_rel_error", (t_sim - t_ref).abs() / t_ref);
}

/// A probe's series in the scaled variables: `(t √(g/H), value / scale)`.
fn scaled(run: &CaseRun<'_>, probe: usize, time_scale: f64, scale: f64) -> Vec<(f64, f64)> {
    let series = &run.main_run().0.series;
    series.time.iter().zip(&series.values[probe]).map(|(t, v)| (t * time_scale, v / scale)).collect()
}

impl CheckKind for PressureSensor {
    fn references(&self, root: &Path, _case_dir: &Path) -> Result<Vec<Table>, String> {
        self.sensors.iter().chain(&self.water_levels).map(|g| metrics::read_table(&root.join(&g.reference))).collect()
    }

    fn evaluate(&self, run: &CaseRun<'_>, references: Vec<Table>) -> Result<Evaluation, ValidationError> {
        let Self { height, density, sensors, water_levels } = self;
        let mut out = Evaluation::default();
        let g = run.gravity();
        let time_scale = (g / height).sqrt();
        let mut references = references.into_iter();
        let method = run.method;
        let mut level_errors = Vec::new();
        for (gauges, is_pressure) in [(sensors, true), (water_levels, false)] {
            for gauge in gauges {
                let measured = references.next().expect("read before the run");
                let values = &mut out.values;
                let mut insert = |name: &str, value: f64| {
                    values.insert(format!("{}_{name}", gauge.label), value);
                };
                let scale = if is_pressure { density * g * height } else { *height };
                let simulated = scaled(run, gauge.probe, time_scale, scale);
                // Compared over the simulated time window only.
                let t_end = simulated.last().map_or(0.0, |s| s.0);
                let measured: Vec<(f64, f64)> = measured.into_iter().filter(|m| m.0 <= t_end).collect();
                let (what, y_label) = if is_pressure {
                    peak_metrics(&simulated, &measured, &mut insert);
                    arrival_metrics(&simulated, &measured, &mut insert);
                    ("pressure", "p / (ρ g H)")
                } else {
                    let (rms, samples) = metrics::rms_difference(&simulated, &measured);
                    insert("water_level_rms_over_height", rms);
                    insert("water_level_samples_compared", samples as f64);
                    level_errors.push(rms);
                    ("water level", "h / H")
                };
                out.figures.push(run.figure(
                    &format!("{}_series", gauge.label),
                    &format!("{} {what}", gauge.label),
                    "t √(g/H)",
                    y_label,
                    vec![line(sim(method, ""), simulated), line("measured", measured)],
                ));
            }
        }
        if !level_errors.is_empty() {
            // NaN (a gauge with nothing compared) is the largest: it fails any tolerance.
            let worst = level_errors.iter().copied().fold(0.0, |a: f64, b| if b.is_nan() || b > a { b } else { a });
            out.values.insert("water_level_rms_over_height_max".to_string(), worst);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn arrival_and_mean_after_it() {
        // A ramp to 2 at t = 1, then flat: the 0.5 level is crossed at t = 0.25 and the mean over
        // [0.25, 0.75] of the ramp 2t is 1.
        let ramp: Vec<(f64, f64)> = (0..=40).map(|k| k as f64 * 0.05).map(|t| (t, (2.0 * t).min(2.0))).collect();
        let mut values = BTreeMap::new();
        arrival_metrics(&ramp, &ramp, |k, v| {
            values.insert(k.to_string(), v);
        });
        assert!((values["arrival_time"] - 0.25).abs() < 1e-12);
        assert!((values["mean_pressure_after_arrival"] - 1.0).abs() < 1e-12);
        assert_eq!(values["arrival_rel_error"], 0.0);
    }
}
