//! A granular column collapsing under a viscous liquid against measured fronts, deposit profiles
//! and base pore pressures (Rondon, Pouliquen & Aussillous 2011).

use super::shared::{dots, insert_medians, line, sim};
use super::{CaseRun, CheckKind, Evaluation, Table};
use crate::{ValidationError, metrics};
use serde::{Deserialize, Serialize};
use silt_runner::RunOutcome;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The submerged collapse of a column of length L0 and height H0 against the wall at
/// `back_wall_x`, against the measured series:
/// - the front L(t) (the sediment's `PhaseFront` probe plus half a spacing, the edge of its
///   last particle) against the measured front: `front_mean_rel_error` (mean |L − L_ref|/L_ref
///   over the measured times the run reaches), `front_offset_m` (L_ref − L at the first measured
///   time: the measured series starts about 1 cm ahead of a 6 cm column, see SOURCE.md);
/// - the deposit surface at each measured time the run reaches: `deposit_rms_over_height_t<t>`
///   (RMS vertical distance at the measured points over H0), and the last one reached as
///   `deposit_rms_over_height_last`; where each deposit is at least one spacing thick
///   (`resolved_front_t<t>_m`, `reference_resolved_front_t<t>_m`,
///   `resolved_front_rel_error_t<t>`): the front as far as the run's spacing can resolve it;
///   and the front at that time against the end of the measured surface
///   (`deposit_end_t<t>_m`, `reference_deposit_end_t<t>_m`, `deposit_end_rel_error_t<t>`), with
///   how far the measured front series stands ahead of the same record's surface
///   (`reference_front_minus_deposit_end_t<t>_m`: the two measured fronts disagree, see
///   validation/submerged_collapse_dense/case.ron);
/// - the final runout L∞ − L0 (the front at the run's end, and the last measured front):
///   `final_runout_m`, `reference_final_runout_m`, `final_runout_rel_error`; the time to 90 % of
///   it (`t90_s`, `reference_t90_s`, `t90_rel_error`);
/// - the base's excess pore pressure (each `PorePressure` probe against the measured series):
///   `<label>_pore_pressure_extremum_pa` (the value farthest from 0, signed) and its measured
///   counterpart, `<label>_pore_pressure_sign_right` (1 when both have the same sign),
///   `<label>_pore_pressure_rms_over_extremum`, and the simulated extremum within the measured
///   record's time span, `<label>_pore_pressure_extremum_over_record_pa` (the record starts
///   after 1.1 s, when the loose column's simulated peak is long past: the whole run's extremum
///   compares a value the experiment did not record);
/// - with `other_case`, `runout_over_other` (this run's final runout over that case's, in the
///   same validation, same method);
/// - with `repeats`, the case's run is repeated with each of those reorder intervals (the order
///   of the particles in memory, and so the round-off of every sum, differs; a single-precision
///   change moved the dense runout by 14 points of error), and `front_mean_rel_error`,
///   `final_runout_rel_error`, `t90_rel_error` and `deposit_rms_over_height_last` gain
///   `_median` (over the case's run and its repeats) and `_spread` (largest minus smallest).
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct SubmergedCollapse {
    /// Name of the sediment fluid (its surface column in the profile CSV).
    pub sediment: String,
    /// Column length L0 [m].
    pub column_length: f64,
    /// Column height H0 [m].
    pub column_height: f64,
    /// x of the wall behind the column [m].
    pub back_wall_x: f64,
    /// Index of the sediment's `PhaseFront` probe.
    pub front_probe: usize,
    /// Measured front: time [s] against length from the back wall, relative to the workspace
    /// root, in units of `front_unit` metres.
    pub front: PathBuf,
    /// Metres per unit of the measured front's length (0.01 for cm).
    pub front_unit: f64,
    /// Measured deposit surfaces: `(time [s], file of x [m], y [m])`.
    pub profiles: Vec<(f64, PathBuf)>,
    /// The base's measured excess pore pressure, time [s] against Pa.
    pub pore_pressure: PathBuf,
    /// `PorePressure` probes compared with it: `(label, probe index)`.
    pub pore_probes: Vec<(String, usize)>,
    /// Another case whose final runout this one's is compared with, if any.
    #[serde(default)]
    pub other_case: Option<String>,
    /// Reorder intervals [steps] of the repeats of the case's run (none by default; not run
    /// for the refinement study's spacings).
    #[serde(default)]
    pub repeats: Vec<u64>,
}

/// The time at which `series` first reaches `level` (linear between samples), NaN if never.
fn first_reaching(series: &[(f64, f64)], level: f64) -> f64 {
    metrics::first_crossing(series, level - 1e-12).unwrap_or(f64::NAN)
}

/// The largest x at which the profile is at least `thickness` high (NaN if nowhere).
fn thick_until(profile: &[(f64, f64)], thickness: f64) -> f64 {
    profile.iter().filter(|p| p.1 >= thickness * (1.0 - 1e-9)).map(|p| p.0).fold(f64::NAN, f64::max)
}

/// The value of `series` farthest from zero, signed (NaN when empty).
fn extremum(series: &[(f64, f64)]) -> f64 {
    series.iter().map(|p| p.1).fold(f64::NAN, |best, v| if best.is_nan() || v.abs() > best.abs() { v } else { best })
}

/// The final runout L∞ − L0 and the time to 90 % of it, simulated and measured.
struct Runout {
    final_runout: f64,
    reference: f64,
    t90: f64,
    reference_t90: f64,
}

impl Runout {
    /// From the front length L (from the back wall) at the times `ts` and the measured front.
    fn of(ts: &[f64], ls: &[f64], measured_front: &[(f64, f64)], column_length: f64) -> Self {
        let simulated: Vec<(f64, f64)> = ts.iter().zip(ls).map(|(t, l)| (*t, l - column_length)).collect();
        let measured: Vec<(f64, f64)> = measured_front.iter().map(|(t, l)| (*t, l - column_length)).collect();
        let final_runout = simulated.last().map_or(f64::NAN, |p| p.1);
        let reference = measured.last().map_or(f64::NAN, |p| p.1);
        let t90 = first_reaching(&simulated, 0.9 * final_runout);
        let reference_t90 = first_reaching(&measured, 0.9 * reference);
        Self { final_runout, reference, t90, reference_t90 }
    }

    fn rel_error(&self) -> f64 {
        (self.final_runout - self.reference).abs() / self.reference
    }

    fn t90_rel_error(&self) -> f64 {
        (self.t90 - self.reference_t90).abs() / self.reference_t90
    }
}

/// A run's deposit surface at one measured time, beside the measured one.
struct Deposit {
    time: f64,
    simulated: Vec<(f64, f64)>,
    /// The measured surface, x from the back wall's position.
    measured: Vec<(f64, f64)>,
    rms_over_height: f64,
}

/// One run (the case's or a repeat) against the measurements.
struct Realisation {
    /// The front `(t, x)`, and its times and lengths from the back wall.
    front: Vec<(f64, f64)>,
    ts: Vec<f64>,
    ls: Vec<f64>,
    errors: metrics::RelativeErrors,
    runout: Runout,
    /// At each measured time the run reached.
    deposits: Vec<Deposit>,
}

impl Realisation {
    /// The RMS vertical distance over H0 at the last measured time the run reached.
    fn last_deposit_rms(&self) -> f64 {
        self.deposits.last().map_or(f64::NAN, |d| d.rms_over_height)
    }

    /// What the repeats take medians of.
    fn headline(&self) -> [(&'static str, f64); 4] {
        [
            ("front_mean_rel_error", self.errors.mean_abs),
            ("final_runout_rel_error", self.runout.rel_error()),
            ("t90_rel_error", self.runout.t90_rel_error()),
            ("deposit_rms_over_height_last", self.last_deposit_rms()),
        ]
    }
}

impl SubmergedCollapse {
    /// A run's front `(t, x)`: the probe's centre plus half a spacing.
    fn front_of(&self, outcome: &RunOutcome, spacing: f64) -> Vec<(f64, f64)> {
        let series = &outcome.series;
        series.time.iter().zip(&series.values[self.front_probe]).map(|(t, x)| (*t, x + 0.5 * spacing)).collect()
    }

    /// A run's deposit surface `(x, y)` of `phase` at `time`: the profile written at the first
    /// step at or after it (within 0.1 s), empty columns at 0.
    fn deposit_of(outcome: &RunOutcome, time: f64, phase: usize) -> Option<Vec<(f64, f64)>> {
        let profile = outcome.profiles.iter().find(|p| p.time >= time - 1e-9 && p.time - time < 0.1)?;
        let top = &profile.top_of_phase[phase];
        Some(profile.x.iter().zip(top).map(|(&x, &y)| (x, if y.is_finite() { y } else { 0.0 })).collect())
    }

    /// One run's front, runout and deposit surfaces against the measured ones.
    fn realisation(
        &self,
        outcome: &RunOutcome,
        spacing: f64,
        phase: Option<usize>,
        measured_front: &[(f64, f64)],
        measured_profiles: &[Table],
    ) -> Realisation {
        let back = self.back_wall_x;
        let front = self.front_of(outcome, spacing);
        let end = front.last().map_or(0.0, |p| p.0);
        let (ts, ls): (Vec<f64>, Vec<f64>) = front.iter().map(|&(t, x)| (t, x - back)).unzip();
        let errors = metrics::relative_errors(&ts, &ls, measured_front, end);
        let runout = Runout::of(&ts, &ls, measured_front, self.column_length);
        let deposits = self
            .profiles
            .iter()
            .zip(measured_profiles)
            .filter_map(|((time, _), measured)| {
                let ours = Self::deposit_of(outcome, *time, phase?)?;
                let shifted: Vec<(f64, f64)> = measured.iter().map(|(x, y)| (back + x, *y)).collect();
                let rms = metrics::rms_vertical_distance(&ours, &shifted) / self.column_height;
                Some(Deposit { time: *time, simulated: ours, measured: shifted, rms_over_height: rms })
            })
            .collect();
        Realisation { front, ts, ls, errors, runout, deposits }
    }

    /// The final front of the same method's run of `case` in this validation, from its
    /// `diagnostics.csv` (the column of the probe `front_probe` there), if it ran.
    fn other_final_front(&self, run: &CaseRun<'_>, case: &str) -> Option<f64> {
        let dir = run.options.report_dir.join("runs").join(format!("{case}_{}", run.method));
        let text = std::fs::read_to_string(dir.join("diagnostics.csv")).ok()?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next()?.split(',').collect();
        let column = header.iter().position(|h| h.starts_with(&format!("probe{}_", self.front_probe)))?;
        let last = lines.rfind(|l| !l.trim().is_empty())?;
        last.split(',').nth(column)?.trim().parse::<f64>().ok().map(|x| x + 0.5 * run.scene.particle_spacing)
    }
}

impl CheckKind for SubmergedCollapse {
    fn references(&self, root: &Path, _case_dir: &Path) -> Result<Vec<Table>, String> {
        let mut tables = vec![metrics::read_table(&root.join(&self.front))?];
        for (_, file) in &self.profiles {
            tables.push(metrics::read_table(&root.join(file))?);
        }
        // The digitised pressure is not in time order.
        let mut pressure = metrics::read_table(&root.join(&self.pore_pressure))?;
        pressure.sort_by(|a, b| a.0.total_cmp(&b.0));
        tables.push(pressure);
        Ok(tables)
    }

    fn evaluate(&self, run: &CaseRun<'_>, references: Vec<Table>) -> Result<Evaluation, ValidationError> {
        let mut out = Evaluation::default();
        let (outcome, _) = run.main_run();
        let mut references = references.into_iter();
        let measured_front: Vec<(f64, f64)> =
            references.next().unwrap_or_default().into_iter().map(|(t, l)| (t, l * self.front_unit)).collect();
        let measured_profiles: Vec<Table> =
            (0..self.profiles.len()).map(|_| references.next().unwrap_or_default()).collect();
        let measured_pressure = references.next().unwrap_or_default();
        let values = &mut out.values;
        let back = self.back_wall_x;
        let spacing = run.scene.particle_spacing;
        let phase = run.scene.fluids.iter().position(|f| f.name == self.sediment);
        let main = self.realisation(outcome, spacing, phase, &measured_front, &measured_profiles);

        // The front against time.
        let errors = &main.errors;
        values.insert("front_mean_rel_error".into(), errors.mean_abs);
        values.insert("front_mean_signed_error".into(), errors.mean_signed);
        values.insert("front_points_compared".into(), errors.n_points as f64);
        if let Some(&(t_first, l_first)) = measured_front.first()
            && let Some(l) = metrics::interpolate(&main.ts, &main.ls, t_first)
        {
            values.insert("front_offset_m".into(), l_first - l);
        }

        // Final runout and the time to 90 % of it.
        let runout = &main.runout;
        let final_runout = runout.final_runout;
        values.insert("final_runout_m".into(), final_runout);
        values.insert("reference_final_runout_m".into(), runout.reference);
        values.insert("final_runout_rel_error".into(), runout.rel_error());
        values.insert("t90_s".into(), runout.t90);
        values.insert("reference_t90_s".into(), runout.reference_t90);
        values.insert("t90_rel_error".into(), runout.t90_rel_error());
        let reference_front_line: Vec<(f64, f64)> = measured_front.iter().map(|(t, l)| (*t, back + l)).collect();
        // The end of each measured surface, the record's other measure of the front.
        let profile_ends: Vec<(f64, f64)> = self
            .profiles
            .iter()
            .zip(&measured_profiles)
            .filter(|(_, measured)| !measured.is_empty())
            .map(|((time, _), measured)| (*time, back + measured.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max)))
            .collect();
        out.figures.push(run.figure(
            "front",
            "front against time",
            "t [s]",
            "front x [m]",
            vec![
                line(sim(run.method, ""), main.front.clone()),
                dots("Rondon et al. (2011), front", reference_front_line),
                dots("Rondon et al. (2011), end of the measured surface", profile_ends.clone()),
            ],
        ));
        let (measured_ts, measured_ls): (Vec<f64>, Vec<f64>) = measured_front.iter().copied().unzip();
        for &(time, end) in &profile_ends {
            let t = format!("{time}");
            let reference = end - back;
            values.insert(format!("reference_deposit_end_t{t}_m"), reference);
            if let Some(series) = metrics::interpolate(&measured_ts, &measured_ls, time) {
                values.insert(format!("reference_front_minus_deposit_end_t{t}_m"), series - reference);
            }
            if let Some(ours) = metrics::interpolate(&main.ts, &main.ls, time) {
                values.insert(format!("deposit_end_t{t}_m"), ours);
                values.insert(format!("deposit_end_rel_error_t{t}"), (ours - reference).abs() / reference);
            }
        }

        // Deposit profiles at the measured times the run reached.
        let column = format!("{}_surface_m", self.sediment);
        // Every measured time in one chart as well, each time's pair in its own colour.
        let mut all_times = Vec::new();
        for deposit in &main.deposits {
            let (ours, shifted) = (&deposit.simulated, &deposit.measured);
            let t = format!("{}", deposit.time);
            values.insert(format!("deposit_rms_over_height_t{t}"), deposit.rms_over_height);
            // Where each deposit is at least one spacing thick: what a run at this spacing can
            // resolve of a front whose last centimetres are a few grains thick.
            let (sim_edge, measured_edge) = (thick_until(ours, spacing), thick_until(shifted, spacing));
            values.insert(format!("resolved_front_t{t}_m"), sim_edge - back);
            values.insert(format!("reference_resolved_front_t{t}_m"), measured_edge - back);
            values.insert(
                format!("resolved_front_rel_error_t{t}"),
                (sim_edge - measured_edge).abs() / (measured_edge - back),
            );
            all_times.push(line(sim(run.method, &format!("t = {t} s")), ours.clone()));
            all_times.push(dots(format!("Rondon et al. (2011), t = {t} s"), shifted.clone()));
            out.figures.push(run.figure(
                &format!("deposit_t{t}"),
                &format!("deposit surface at t = {t} s (column: {column})"),
                "x [m]",
                "y [m]",
                vec![line(sim(run.method, ""), ours.clone()), dots("Rondon et al. (2011)", shifted.clone())],
            ));
        }
        if !all_times.is_empty() {
            out.figures.push(run.figure(
                "deposits",
                "deposit surfaces at the measured times",
                "x [m]",
                "y [m]",
                all_times,
            ));
        }
        values.insert("deposit_rms_over_height_last".into(), main.last_deposit_rms());

        // The base's excess pore pressure.
        let series = &outcome.series;
        if run.scene.physics.pore_pressure.is_none() {
            out.notes.push(
                "no pore-pressure module in this scene: the base's excess pore pressure is not modelled".to_string(),
            );
        } else {
            let reference_extremum = extremum(&measured_pressure);
            let record_start = measured_pressure.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
            let record_end = measured_pressure.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
            let mut lines = vec![dots("Rondon et al. (2011)", measured_pressure.clone())];
            for (label, probe) in &self.pore_probes {
                let Some(values_of) = series.values.get(*probe) else { continue };
                let simulated: Vec<(f64, f64)> = series.time.iter().copied().zip(values_of.iter().copied()).collect();
                let ours = extremum(&simulated);
                values.insert(format!("{label}_pore_pressure_extremum_pa"), ours);
                values.insert(format!("{label}_reference_pore_pressure_extremum_pa"), reference_extremum);
                values.insert(
                    format!("{label}_pore_pressure_extremum_over_record_pa"),
                    extremum(&metrics::window(&simulated, record_start, record_end)),
                );
                let right = ours.signum() == reference_extremum.signum() && ours != 0.0;
                values.insert(format!("{label}_pore_pressure_sign_right"), if right { 1.0 } else { 0.0 });
                let (rms, _) = metrics::rms_difference(&simulated, &measured_pressure);
                values.insert(format!("{label}_pore_pressure_rms_over_extremum"), rms / reference_extremum.abs());
                lines.push(line(sim(run.method, label), simulated));
            }
            out.figures.push(run.figure(
                "pore_pressure",
                "excess pore pressure at the base",
                "t [s]",
                "p_e [Pa]",
                lines,
            ));
        }
        if !self.repeats.is_empty() && !run.refinement_run {
            let mut realisations: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
            let mut keep = |realisation: &Realisation| {
                for (name, value) in realisation.headline() {
                    realisations.entry(name).or_default().push(value);
                }
            };
            keep(&main);
            for &interval in &self.repeats {
                let mut scene = run.scene.clone();
                scene.numerics.reorder_interval = interval;
                let (repeat, _) = run.run_repeat(&scene, &format!("reorder_{interval}"))?;
                keep(&self.realisation(&repeat, spacing, phase, &measured_front, &measured_profiles));
            }
            insert_medians(realisations, values);
        }
        if let Some(case) = &self.other_case {
            match self.other_final_front(run, case) {
                Some(other_front) => {
                    values.insert("runout_over_other".into(), final_runout / (other_front - back - self.column_length));
                }
                None => out.notes.push(format!("{case} did not run in this validation: no runout comparison")),
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_extremum_over_the_record_leaves_out_what_came_before_it() {
        // A peak of 280 Pa at 0.1 s, then a plateau near 140 Pa; the record runs from 1.1 s.
        let simulated = [(0.1, 280.0), (0.5, 200.0), (1.0, 150.0), (1.2, 141.0), (2.0, 120.0), (9.0, -5.0)];
        assert_eq!(extremum(&simulated), 280.0);
        assert_eq!(extremum(&metrics::window(&simulated, 1.127, 8.0)), 141.0);
        // Suction keeps its sign; an empty window is NaN, not 0.
        assert_eq!(extremum(&metrics::window(&[(1.5, -90.0), (2.0, -120.0), (3.0, 40.0)], 1.0, 4.0)), -120.0);
        assert!(extremum(&metrics::window(&simulated, 20.0, 30.0)).is_nan());
    }
}
