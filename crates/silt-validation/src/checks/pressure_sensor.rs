//! Wall pressure sensors and water-level gauges against measured time series (a dam break
//! hitting a wall, Lobovsky et al. 2014).

use super::shared::{insert_medians, line, sim};
use super::{CaseRun, CheckKind, Evaluation, Table};
use crate::{ValidationError, metrics};
use serde::{Deserialize, Serialize};
use silt_runner::ProbeSeries;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Pressure probes and water-level probes against measured series, in `t √(g/H)` and
/// `p/(ρgH)` or `h/H`.
///
/// With `repeats`, the case's run is repeated with each of those reorder intervals (the order
/// of the sums changes, nothing else), and every relative error of the pressure sensors gets
/// its median over the realisations (the case's own run and the repeats),
/// `<metric>_median`, and their spread (largest minus smallest), `<metric>_spread`: a splash
/// on a sensor a few millimetres high is steered by round-off, so that one realisation's
/// arrival or mean pressure can move by more than its target's width.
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
    /// Reorder intervals [steps] of the repeats of the case's run (none by default; not run
    /// for the refinement study's spacings).
    #[serde(default)]
    pub repeats: Vec<u64>,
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
fn scaled(series: &ProbeSeries, probe: usize, time_scale: f64, scale: f64) -> Vec<(f64, f64)> {
    series.time.iter().zip(&series.values[probe]).map(|(t, v)| (t * time_scale, v / scale)).collect()
}

/// The sensor metrics of one series, `<label>_<name>`: peak, arrival and the mean after it
/// (as the case's own run gets them).
fn sensor_metrics(label: &str, simulated: &[(f64, f64)], measured: &[(f64, f64)], mut insert: impl FnMut(String, f64)) {
    let mut named = |name: &str, value: f64| insert(format!("{label}_{name}"), value);
    peak_metrics(simulated, measured, &mut named);
    arrival_metrics(simulated, measured, &mut named);
}

impl CheckKind for PressureSensor {
    fn references(&self, root: &Path, _case_dir: &Path) -> Result<Vec<Table>, String> {
        self.sensors.iter().chain(&self.water_levels).map(|g| metrics::read_table(&root.join(&g.reference))).collect()
    }

    fn evaluate(&self, run: &CaseRun<'_>, references: Vec<Table>) -> Result<Evaluation, ValidationError> {
        let Self { height, density, sensors, water_levels, repeats } = self;
        let mut out = Evaluation::default();
        let g = run.gravity();
        let time_scale = (g / height).sqrt();
        let mut references = references.into_iter();
        let method = run.method;
        let mut level_errors = Vec::new();
        let main_series = &run.main_run().0.series;
        let pressure_scale = density * g * height;
        // The pressure sensors' measured series, kept for the repeats.
        let mut sensor_references = Vec::new();
        for (gauges, is_pressure) in [(sensors, true), (water_levels, false)] {
            for gauge in gauges {
                let measured = references.next().expect("read before the run");
                let values = &mut out.values;
                let scale = if is_pressure { pressure_scale } else { *height };
                let simulated = scaled(main_series, gauge.probe, time_scale, scale);
                // Compared over the simulated time window only.
                let t_end = simulated.last().map_or(0.0, |s| s.0);
                let measured: Vec<(f64, f64)> = measured.into_iter().filter(|m| m.0 <= t_end).collect();
                let (what, y_label) = if is_pressure {
                    sensor_metrics(&gauge.label, &simulated, &measured, |name, value| {
                        values.insert(name, value);
                    });
                    sensor_references.push((gauge, measured.clone()));
                    ("pressure", "p / (ρ g H)")
                } else {
                    let (rms, samples) = metrics::rms_difference(&simulated, &measured);
                    values.insert(format!("{}_water_level_rms_over_height", gauge.label), rms);
                    values.insert(format!("{}_water_level_samples_compared", gauge.label), samples as f64);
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
        if !repeats.is_empty() && !run.refinement_run {
            // Every relative error of the sensors, over the case's run and its repeats.
            let mut realisations: BTreeMap<String, Vec<f64>> = BTreeMap::new();
            let mut keep = |name: String, value: f64| {
                if name.ends_with("_rel_error") {
                    realisations.entry(name).or_default().push(value);
                }
            };
            let mut repeated = Vec::new();
            for &interval in repeats {
                let mut scene = run.scene.clone();
                scene.numerics.reorder_interval = interval;
                repeated.push((interval, run.run_repeat(&scene, &format!("reorder_{interval}"))?.0.series));
            }
            let realisations_series =
                std::iter::once((None, main_series)).chain(repeated.iter().map(|(k, s)| (Some(*k), s)));
            for (interval, series) in realisations_series {
                for (gauge, measured) in &sensor_references {
                    let simulated = scaled(series, gauge.probe, time_scale, pressure_scale);
                    sensor_metrics(&gauge.label, &simulated, measured, &mut keep);
                    let key = format!("{}_series", gauge.label);
                    if let (Some(interval), Some(figure)) = (interval, out.figures.iter_mut().find(|f| f.key == key)) {
                        figure.series.push(line(sim(method, &format!(", reorder every {interval}")), simulated));
                    }
                }
            }
            insert_medians(realisations, &mut out.values);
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
    use super::super::shared::median;
    use super::*;

    #[test]
    fn median_of_realisations() {
        assert_eq!(median(&mut [0.3, 0.1, 0.2]), 0.2);
        assert_eq!(median(&mut [0.4, 0.1, 0.2, 0.3]), 0.25);
        assert!(median(&mut []).is_nan());
        // A realisation whose metric is undefined (no arrival: NaN) sorts last.
        assert_eq!(median(&mut [f64::NAN, 0.1, 0.2]), 0.2);
    }

    #[test]
    fn sensor_metrics_are_named_by_the_sensor() {
        let ramp: Vec<(f64, f64)> = (0..=40).map(|k| k as f64 * 0.05).map(|t| (t, (2.0 * t).min(2.0))).collect();
        let mut values = BTreeMap::new();
        sensor_metrics("sensor1", &ramp, &ramp, |k, v| {
            values.insert(k, v);
        });
        assert_eq!(values["sensor1_arrival_rel_error"], 0.0);
        assert_eq!(values["sensor1_peak_pressure_ratio"], 2.0);
        assert!((values["sensor1_mean_pressure_after_arrival"] - 1.0).abs() < 1e-12);
    }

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
