//! Layers at rest (e.g. water over sediment) against layered hydrostatics.

use super::shared::{line, pressure_figure, probes_exist, rest_metrics, settled_metrics};
use super::{CaseRun, CheckKind, Evaluation, Table};
use crate::ValidationError;
use serde::{Deserialize, Serialize};

/// Layers at rest (e.g. water over sediment) against layered hydrostatics: the pressure at
/// each probe against `Σ ρ_k g h_k` of the layers above it, and the same rest metrics as
/// [`Hydrostatic`](super::Hydrostatic).
#[derive(Clone, Debug, Deserialize, Serialize)]
pub struct LayeredHydrostatic {
    /// (thickness [m], density [kg/m³]) of each layer, from the bottom (y = 0) up.
    pub layers: Vec<(f64, f64)>,
    /// (probe index, probe height y [m]) of each pressure probe compared.
    pub probes: Vec<(usize, f64)>,
    /// Index of a wall-load probe on the floor (`Probe::WallLoad`), if the scene has one,
    /// against the weight of all the layers (`bottom_load_rel_error`, `bottom_load_noise_rel`):
    /// a point probe reads the compression of the particles around it, which a rearranging
    /// surface row changes, where the load is what the layers press on the floor.
    #[serde(default)]
    pub bottom_load_probe: Option<usize>,
    /// Start of the settled period [s].
    pub settled_after: f64,
    /// Tank inside, lower-left [m].
    pub tank_min: (f64, f64),
    /// Tank inside, upper-right [m].
    pub tank_max: (f64, f64),
}

impl CheckKind for LayeredHydrostatic {
    fn evaluate(&self, run: &CaseRun<'_>, _references: Vec<Table>) -> Result<Evaluation, ValidationError> {
        let Self { layers, probes, bottom_load_probe, settled_after, tank_min, tank_max } = self;
        let mut out = Evaluation::default();
        let (outcome, n_initial) = run.main_run();
        let series = &outcome.series;
        let g = run.gravity();
        // Pressure at height y: the weight of everything above it.
        let exact = |y: f64| {
            let mut bottom_of_layer = 0.0;
            let mut p = 0.0;
            for &(thickness, density) in layers {
                let top = bottom_of_layer + thickness;
                p += density * g * (top - y.max(bottom_of_layer)).max(0.0);
                bottom_of_layer = top;
            }
            p
        };
        let bottom = exact(0.0);
        probes_exist(probes.iter().map(|p| &p.0).chain(bottom_load_probe), series, run.case_dir)?;
        if let Some(probe) = *bottom_load_probe {
            settled_metrics(series, (probe, *settled_after), (bottom, bottom), "bottom_load", &mut out.values);
        }
        for &(probe, y) in probes {
            let name = format!("probe{probe}_pressure");
            settled_metrics(series, (probe, *settled_after), (exact(y), bottom), &name, &mut out.values);
        }
        let depth: f64 = layers.iter().map(|l| l.0).sum();
        rest_metrics(outcome, *n_initial, (g * depth).sqrt(), *tank_min, *tank_max, &mut out.values);
        let exact_line: Vec<(f64, f64)> = (0..=100).map(|k| depth * k as f64 / 100.0).map(|y| (exact(y), y)).collect();
        out.figures.push(pressure_figure(run, outcome, line("layered hydrostatics", exact_line)));
        Ok(out)
    }
}
