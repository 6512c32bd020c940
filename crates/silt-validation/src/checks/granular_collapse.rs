//! Dry granular column collapse against scaling laws of the deposit.

use super::shared::{dots, line, sim};
use super::{CaseRun, CheckKind, Evaluation, Table};
use crate::{ValidationError, metrics};
use serde::{Deserialize, Serialize};
use silt_particles::Kind;

/// Dry granular column collapse (column of width L0 against the wall at x = `back_wall_x`,
/// the first region a `Box` whose top the check sets to a L0), at each aspect ratio a:
/// at the end, the runout (L∞ − L0)/L0 with L∞ the deposit's front ([`deposit_front`]:
/// its farthest particle, `a<a>_runout`), the final height H∞/L0 from the surface profile
/// (`a<a>_height`), each against its scaling law (`..._law`, `..._rel_error`), and the
/// deposit angle (least-squares slope of the surface where it is between 20 % and 80 % of
/// H∞, `a<a>_deposit_angle_deg`) against atan μ_s (`a<a>_deposit_angle_rel_error`); the
/// exponent of the runout fitted over the aspect ratios (`runout_exponent`); the final
/// rms speed (`a<a>_final_rms_speed`: a deposit still creeping is not final).
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct GranularCollapse {
    /// Column width L0 [m].
    pub column_width: f64,
    /// x of the wall behind the column [m].
    pub back_wall_x: f64,
    /// Aspect ratios a = H0/L0.
    pub aspect_ratios: Vec<f64>,
    /// μ_s of the material (angle of repose atan μ_s).
    pub mu_s: f64,
    /// Runout law (L∞ − L0)/L0 = c a^e, by pieces `(a_max, c, e)` in ascending a_max.
    pub runout_law: Vec<(f64, f64, f64)>,
    /// Height law H∞/L0 = c a^e, by pieces `(a_max, c, e)`.
    pub height_law: Vec<(f64, f64, f64)>,
}

/// The front of the deposit [m]: walking out from the back wall along the particles in order of
/// x, the last one before a gap wider than two spacings, plus half a spacing (a grain thrown
/// clear of the deposit is not its front); `None` without particles.
///
/// Read from the particles, not from a surface profile's bins, so that the runout is continuous
/// in the flow: it was the last 0.2 L0 bin whose surface stood one spacing above the floor,
/// which moved in steps of 8 % of the a = 2 runout and hung on whether the single row at the
/// toe, whose nominal surface is exactly one spacing, had settled a fraction of a spacing into
/// the floor's particles. The scaling laws' L∞ is the deposit's extent (Lube et al. 2005).
fn deposit_front(mut x: Vec<f64>, back_wall_x: f64, l0: f64) -> Option<f64> {
    x.retain(|x| x.is_finite() && *x >= back_wall_x);
    x.sort_by(f64::total_cmp);
    let mut front = *x.first()?;
    for &next in &x[1..] {
        if next - front > 2.0 * l0 {
            break;
        }
        front = next;
    }
    Some(front + 0.5 * l0)
}

/// The value of a piecewise power law `(a_max, c, e)` at a.
fn law(pieces: &[(f64, f64, f64)], a: f64) -> f64 {
    pieces.iter().find(|p| a <= p.0).or(pieces.last()).map_or(f64::NAN, |&(_, c, e)| c * a.powf(e))
}

impl CheckKind for GranularCollapse {
    fn runs_own_variants(&self) -> bool {
        true
    }

    fn evaluate(&self, run: &CaseRun<'_>, _references: Vec<Table>) -> Result<Evaluation, ValidationError> {
        let Self { aspect_ratios, runout_law, height_law, .. } = self;
        let mut out = Evaluation::default();
        let mut runouts = Vec::new();
        for &a in aspect_ratios {
            if run.refinement_run && !run.refines_variant(&format!("a{a}")) {
                continue;
            }
            if let Some(runout) = self.column(run, a, &mut out)? {
                runouts.push((a, runout));
            }
        }
        let values = &mut out.values;
        if runouts.len() >= 2 {
            // The slope of ln runout against ln a.
            values.insert("runout_exponent".to_string(), metrics::observed_order(&runouts));
        }
        let (a_min, a_max) = aspect_ratios.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &a| (lo.min(a), hi.max(a)));
        let law_line = |pieces: &[(f64, f64, f64)]| -> Vec<(f64, f64)> {
            (0..=50).map(|k| a_min + (a_max - a_min) * k as f64 / 50.0).map(|a| (a, law(pieces, a))).collect()
        };
        let of = |suffix: &str| -> Vec<(f64, f64)> {
            aspect_ratios.iter().filter_map(|a| values.get(&format!("a{a}_{suffix}")).map(|v| (*a, *v))).collect()
        };
        // The runout and the height at each aspect ratio against their laws.
        let chart = |key: &str, what: &str, y_label: &str, pieces: &[(f64, f64, f64)]| {
            let series = vec![dots(sim(run.method, ""), of(key)), line("scaling law", law_line(pieces))];
            run.figure(key, what, "aspect ratio a = H0/L0", y_label, series)
        };
        let runout = chart("runout", "runout", "(L∞ − L0)/L0", runout_law);
        let height = chart("height", "final height", "H∞/L0", height_law);
        out.figures.extend([runout, height]);
        Ok(out)
    }
}

impl GranularCollapse {
    /// Runs the column of aspect ratio `a` and puts its metrics in `out`; its runout, if it has
    /// a deposit.
    fn column(&self, run: &CaseRun<'_>, a: f64, out: &mut Evaluation) -> Result<Option<f64>, ValidationError> {
        let Self { column_width, back_wall_x, mu_s, runout_law, height_law, .. } = self;
        let values = &mut out.values;
        let l0 = run.scene.particle_spacing;
        let mut column = run.scene.clone();
        match column.regions.first_mut().map(|r| &mut r.shape) {
            Some(silt_geometry::Shape::Box { min, max }) => max.1 = min.1 + a * column_width,
            _ => {
                return Err(ValidationError::File {
                    path: run.scene_path.to_path_buf(),
                    message: "regions[0] must be the column, a Box".into(),
                });
            }
        }
        column.output.profiles = Some(silt_scene::ProfileOutput { times: vec![column.end_time], bin_width: None });
        let (o, _) = run.run(&column, &format!("a_{a}"))?;
        let label = format!("a{a}");
        let Some(profile) = o.profiles.last() else {
            values.insert(format!("{label}_diverged"), 1.0);
            return Ok(None);
        };
        let fluid_x: Vec<f64> = {
            let p = &o.simulation.particles;
            (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid).map(|i| p.position[i].x).collect()
        };
        let Some(front) = deposit_front(fluid_x, *back_wall_x, l0) else { return Ok(None) };
        // The deposit's surface: the profile's bins up to the front.
        let deposit: Vec<(f64, f64)> =
            profile.x.iter().copied().zip(profile.free_surface.iter().copied()).take_while(|p| p.0 < front).collect();
        let runout = (front - back_wall_x - column_width) / column_width;
        let height = deposit.iter().map(|p| p.1).fold(0.0, f64::max);
        let (runout_law_value, height_law_value) = (law(runout_law, a), law(height_law, a));
        values.insert(format!("{label}_runout"), runout);
        values.insert(format!("{label}_runout_law"), runout_law_value);
        values.insert(format!("{label}_runout_rel_error"), (runout - runout_law_value).abs() / runout_law_value);
        values.insert(format!("{label}_height"), height / column_width);
        values.insert(format!("{label}_height_law"), height_law_value);
        values.insert(
            format!("{label}_height_rel_error"),
            (height / column_width - height_law_value).abs() / height_law_value,
        );
        let slope: Vec<(f64, f64)> =
            deposit.iter().copied().filter(|p| p.1 >= 0.2 * height && p.1 <= 0.8 * height).collect();
        let angle = metrics::fitted_slope(&slope).map_or(f64::NAN, |s| (-s).atan().to_degrees());
        let repose = mu_s.atan().to_degrees();
        values.insert(format!("{label}_deposit_angle_deg"), angle);
        values.insert(format!("{label}_deposit_angle_rel_error"), (angle - repose).abs() / repose);
        let mass: f64 = {
            let p = &o.simulation.particles;
            (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid).map(|i| p.density[i]).sum::<f64>() * l0 * l0
        };
        let kinetic = o.series.kinetic_energy.last().copied().unwrap_or(f64::NAN);
        values.insert(format!("{label}_final_rms_speed"), (2.0 * kinetic / mass).sqrt());
        Ok(Some(runout))
    }
}

#[cfg(test)]
mod tests {
    use super::deposit_front;

    #[test]
    fn the_front_is_the_last_particle_of_the_deposit_not_a_grain_thrown_clear() {
        let l0 = 0.01;
        // A deposit from the wall to 0.245 m in rows one spacing apart, a grain 3 spacings ahead.
        let mut x: Vec<f64> = (0..25).map(|k| 0.005 + k as f64 * l0).collect();
        x.push(0.245 + 3.0 * l0);
        x.reverse();
        let front = deposit_front(x.clone(), 0.0, l0).unwrap();
        assert!((front - 0.25).abs() < 1e-12, "{front}");
        // Gaps of two spacings or less are still the deposit: a grain between them joins the
        // far one to it.
        x.push(0.245 + 1.5 * l0);
        let front = deposit_front(x, 0.0, l0).unwrap();
        assert!((front - (0.25 + 3.0 * l0)).abs() < 1e-12, "{front}");
        assert_eq!(deposit_front(vec![], 0.0, l0), None);
    }
}
