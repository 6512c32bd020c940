//! A tank at rest against hydrostatics.

use super::shared::{line, pressure_figure, probes_exist, rest_metrics, settled_metrics};
use super::{CaseRun, CheckKind, Evaluation, Table};
use crate::ValidationError;
use serde::{Deserialize, Serialize};

/// A tank at rest against hydrostatics.
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct Hydrostatic {
    /// Water depth H [m].
    pub depth: f64,
    /// Density ρ [kg/m³].
    pub density: f64,
    /// Index of the bottom pressure probe (the pressure field by the floor).
    pub bottom_probe: usize,
    /// Index of a wall-load probe on the floor (`Probe::WallLoad`), if the scene has one: the
    /// force the fluid puts on the floor per unit length, which at rest is the water's weight
    /// whatever the pressure field's bias by the wall.
    #[serde(default)]
    pub bottom_load_probe: Option<usize>,
    /// Start of the settled period [s].
    pub settled_after: f64,
    /// Tank inside, lower-left [m].
    pub tank_min: (f64, f64),
    /// Tank inside, upper-right [m].
    pub tank_max: (f64, f64),
}

impl CheckKind for Hydrostatic {
    fn evaluate(&self, run: &CaseRun<'_>, _references: Vec<Table>) -> Result<Evaluation, ValidationError> {
        let Self { depth, density, bottom_probe, bottom_load_probe, settled_after, tank_min, tank_max } = self;
        let mut out = Evaluation::default();
        let (outcome, n_initial) = run.main_run();
        let series = &outcome.series;
        let g = run.gravity();
        let rho_g_h = density * g * depth;
        probes_exist([*bottom_probe].iter().chain(bottom_load_probe), series, run.case_dir)?;
        let settled = (rho_g_h, rho_g_h);
        settled_metrics(series, (*bottom_probe, *settled_after), settled, "bottom_pressure", &mut out.values);
        if let Some(probe) = *bottom_load_probe {
            settled_metrics(series, (probe, *settled_after), settled, "bottom_load", &mut out.values);
        }
        rest_metrics(outcome, *n_initial, (g * depth).sqrt(), *tank_min, *tank_max, &mut out.values);
        let exact_line = vec![(rho_g_h, tank_min.1), (0.0, tank_min.1 + depth)];
        out.figures.push(pressure_figure(run, outcome, line("hydrostatic ρ g (H − y)", exact_line)));
        Ok(out)
    }
}
