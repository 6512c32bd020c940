//! A film on a slope against its analytic steady profile.

use super::shared::{dots, fluid_rows, line, sim};
use super::{CaseRun, CheckKind, Evaluation, Table};
use crate::{ValidationError, metrics};
use serde::{Deserialize, Serialize};
use silt_runner::RunStatus;

/// A film on a slope, periodic in x, against its analytic steady profile: the L2 relative
/// error of the row-averaged velocity (`velocity_l2_rel_error`), and for a Bingham film the
/// depth where u reaches 99 % of the surface speed against the same depth of the exact profile
/// (`plug_depth_rel_error`).
///
/// With the scene's `output.velocity_profiles`, the error is the RMS over the profiles sampled
/// in its window (an L2 norm in space and time over the settled flow), and the record adds the
/// error of their time-mean profile (`velocity_l2_rel_error_of_mean`), their fluctuation about
/// it (`velocity_fluctuation_rel`, the RMS of `‖u(t) − ū‖/‖u_exact‖`) and the end state's error
/// (`velocity_l2_rel_error_final`). Why a window: the particle rows of a sheared film slide
/// past one another and the pair forces of the rows' changing registry make the profile
/// fluctuate by 1–2 % at l0 = 0.005 m (periods near 0.5 s), so one instant's error depends on
/// where in that fluctuation it falls (0.011 to 0.028 over 0.8–3 s of one Bingham run), and
/// an order from three instants is mostly noise. Without the output, the end state's error.
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct FilmProfile {
    /// The law.
    pub law: FilmLaw,
    /// Film depth h [m] (bed at y = 0).
    pub depth: f64,
    /// Density ρ [kg/m³]; G = ρ g_x with the scene's gravity.
    pub density: f64,
}

/// The analytic steady profile of a film flowing down a slope (z from the bed, free surface at
/// z = depth), from `../shared/reference/mu_i_rheology/analytic_solutions.csv`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
pub enum FilmLaw {
    /// Newtonian half-Poiseuille: `u = (G/μ)(h z − z²/2)`.
    Newtonian {
        /// Viscosity μ [Pa·s].
        viscosity: f64,
    },
    /// Bingham: `u = (G/μ_p)(z_y z − z²/2)` below the yield surface `z_y = h − τ_y/G`, a plug above.
    Bingham {
        /// Yield stress τ_y [Pa].
        yield_stress: f64,
        /// Plastic viscosity μ_p [Pa·s].
        plastic_viscosity: f64,
    },
}

impl FilmLaw {
    /// u(z) for a film of depth h driven by G = ρ g sin θ [Pa/m].
    pub fn velocity(&self, z: f64, depth: f64, driving_gradient: f64) -> f64 {
        let z = z.clamp(0.0, depth);
        match *self {
            FilmLaw::Newtonian { viscosity } => driving_gradient / viscosity * (depth * z - 0.5 * z * z),
            FilmLaw::Bingham { yield_stress, plastic_viscosity } => {
                let z_y = (depth - yield_stress / driving_gradient).max(0.0);
                let z = z.min(z_y);
                driving_gradient / plastic_viscosity * (z_y * z - 0.5 * z * z)
            }
        }
    }
}

impl CheckKind for FilmProfile {
    fn runs_own_study(&self) -> bool {
        true
    }

    fn evaluate(&self, run: &CaseRun<'_>, _references: Vec<Table>) -> Result<Evaluation, ValidationError> {
        let Self { law, depth, density } = self;
        let mut out = Evaluation::default();
        let (outcome, _) = run.main_run();
        let driving = density * run.scene.gravity.0.abs();
        let l0 = run.scene.particle_spacing;
        let exact = |z: f64| law.velocity(z, *depth, driving);
        let main = film_errors(outcome, l0, *depth, exact);
        let main_error = main.headline();
        out.values.insert("velocity_l2_rel_error".to_string(), main_error);
        if let Some(window) = &main.window {
            out.values.insert("velocity_l2_rel_error_final".to_string(), main.final_state);
            out.values.insert("velocity_l2_rel_error_of_mean".to_string(), window.of_mean);
            out.values.insert("velocity_fluctuation_rel".to_string(), window.fluctuation);
            out.values.insert("velocity_profile_samples".to_string(), window.samples as f64);
        }
        let exact_line: Vec<(f64, f64)> = (0..=60).map(|k| depth * k as f64 / 60.0).map(|z| (exact(z), z)).collect();
        out.figures.push(run.figure(
            "velocity_profile",
            "velocity profile at the end",
            "u [m/s]",
            "z [m]",
            vec![
                dots(sim(run.method, "rows"), fluid_rows(outcome, l0, *depth).iter().map(|&(z, u)| (u, z)).collect()),
                line("analytic", exact_line),
            ],
        ));
        if let FilmLaw::Bingham { .. } = law {
            let rows = fluid_rows(outcome, l0, *depth);
            let exact_rows: Vec<(f64, f64)> = rows.iter().map(|&(z, _)| (z, exact(z))).collect();
            let (measured, expected) = (plug_depth(&rows, *depth), plug_depth(&exact_rows, *depth));
            out.values.insert("plug_depth_m".to_string(), measured);
            out.values.insert("plug_depth_rel_error".to_string(), (measured - expected).abs() / expected);
        }
        if run.spec.refinement.is_some() {
            let mut points = vec![(l0, main_error)];
            let mut final_points = vec![(l0, main.final_state)];
            // The time-mean profile's error, without the fluctuation about it (the pressure's
            // noise), is the discretisation's own.
            let mut mean_points = vec![(l0, main.window.as_ref().map_or(f64::NAN, |w| w.of_mean))];
            for &h in run.refinement_spacings() {
                let refined = run.scene.with_particle_spacing(h);
                let (o, _) = run.run(&refined, &format!("l0_{h}"))?;
                let errors = (o.summary.status != RunStatus::Diverged).then(|| film_errors(&o, h, *depth, exact));
                let e = errors.as_ref().map_or(f64::NAN, FilmErrors::headline);
                out.values.insert(format!("velocity_l2_rel_error_at_l0_{h}"), e);
                points.push((h, e));
                final_points.push((h, errors.as_ref().map_or(f64::NAN, |e| e.final_state)));
                let window = errors.as_ref().and_then(|e| e.window.as_ref());
                if let Some(window) = window {
                    out.values.insert(format!("velocity_fluctuation_rel_at_l0_{h}"), window.fluctuation);
                    out.values.insert(format!("velocity_l2_rel_error_of_mean_at_l0_{h}"), window.of_mean);
                }
                mean_points.push((h, window.map_or(f64::NAN, |w| w.of_mean)));
            }
            out.values.insert("observed_order".to_string(), metrics::observed_order(&points));
            if main.window.is_some() {
                out.values.insert("observed_order_final".to_string(), metrics::observed_order(&final_points));
                out.values.insert("observed_order_of_mean".to_string(), metrics::observed_order(&mean_points));
            }
        }
        Ok(out)
    }
}

/// A run's profile errors against the exact profile.
struct FilmErrors {
    /// The end state's L2 relative error.
    final_state: f64,
    /// Over the sampled profiles, when the scene samples them.
    window: Option<WindowErrors>,
}

/// The errors of the profiles sampled over a window.
struct WindowErrors {
    /// RMS over the samples of their L2 relative errors.
    rms: f64,
    /// L2 relative error of their time-mean profile.
    of_mean: f64,
    /// RMS over the samples of `‖u(t) − ū‖ / ‖u_exact‖`.
    fluctuation: f64,
    /// Number of samples.
    samples: usize,
}

impl FilmErrors {
    /// The record's `velocity_l2_rel_error`: the window's RMS, or the end state's without one.
    fn headline(&self) -> f64 {
        self.window.as_ref().map_or(self.final_state, |w| w.rms)
    }
}

/// The errors of `outcome`'s film of `depth` [m] at spacing `l0` [m] against `exact`.
fn film_errors(outcome: &silt_runner::RunOutcome, l0: f64, depth: f64, exact: impl Fn(f64) -> f64) -> FilmErrors {
    let final_state = metrics::profile_l2_rel_error(&fluid_rows(outcome, l0, depth), &exact);
    // The film's rows only (as `fluid_rows`): a splash above would not be the film. The samples'
    // rows are the mean's, bin by bin (none where the samples' bins differ).
    let profiles = &outcome.velocity_profiles;
    let window = silt_runner::velocity_profile::mean_profile(profiles).map(|mean| {
        let film: Vec<usize> = (0..mean.len()).filter(|&k| mean[k].0 < depth + l0).collect();
        let mean: Vec<(f64, f64)> = film.iter().map(|&k| mean[k]).collect();
        let samples: Vec<Vec<(f64, f64)>> =
            profiles.iter().map(|p| film.iter().map(|&k| (p.y[k], p.u[k])).collect()).collect();
        let n = samples.len() as f64;
        let norm2: f64 = mean.iter().map(|&(y, _)| exact(y).powi(2)).sum();
        let rms = (samples.iter().map(|s| metrics::profile_l2_rel_error(s, &exact).powi(2)).sum::<f64>() / n).sqrt();
        let fluctuation = (samples
            .iter()
            .map(|s| s.iter().zip(&mean).map(|(a, b)| (a.1 - b.1).powi(2)).sum::<f64>() / norm2)
            .sum::<f64>()
            / n)
            .sqrt();
        WindowErrors { rms, of_mean: metrics::profile_l2_rel_error(&mean, &exact), fluctuation, samples: samples.len() }
    });
    FilmErrors { final_state, window }
}

/// Depth below the surface [m] where a profile first reaches 99 % of its surface speed (linear
/// between rows; the plug of a Bingham film plus the thin layer where it rounds off).
fn plug_depth(rows: &[(f64, f64)], depth: f64) -> f64 {
    let Some(&(_, surface)) = rows.last() else { return f64::NAN };
    let target = 0.99 * surface;
    for w in rows.windows(2) {
        let ((z0, u0), (z1, u1)) = (w[0], w[1]);
        if u0 < target && u1 >= target {
            return depth - (z0 + (target - u0) / (u1 - u0) * (z1 - z0));
        }
    }
    f64::NAN
}
