//! Restart checkpoints: `checkpoint.bin` in the output directory.
//!
//! A checkpoint holds the scene (with any command-line overrides applied), the simulation's
//! [`SimulationState`] and the runner's own progress (frames written, next output times, the
//! diagnostics rows so far). Resuming from it continues bit for bit as the uninterrupted run.
//!
//! Layout (little-endian):
//! `MAGIC` (16 bytes), format version (u32), metadata length (u64), metadata (JSON; every float
//! stored as its IEEE-754 bit pattern so that it comes back exactly), then the columns, each a
//! u64 element count and the raw values, and last an FNV-1a 64 checksum of everything before it.
//! The file is written under a temporary name and renamed into place, so a run killed mid-write
//! leaves the previous checkpoint intact; a damaged file fails the checksum and is refused.

use crate::ProbeSeries;
use serde::{Deserialize, Serialize};
use silt_coupling::SimulationState;
use silt_math::{Real, Vec2};
use silt_particles::{BodyId, Kind, ParticleId, Particles, PhaseId};
use silt_scene::Scene;
use std::io::Write;
use std::path::{Path, PathBuf};

/// File name of the checkpoint inside an output directory.
pub const FILE_NAME: &str = "checkpoint.bin";
const MAGIC: &[u8; 16] = b"SILT-CHECKPOINT\0";
// 3: diagnostics.csv gained the shift columns, so a run checkpointed by version 2 cannot go on
// writing its file. 4: the particles' evolved number density (weakly compressible runs that
// take their pressure from the continuity equation). 6: the sediment's pore state (solid
// fraction and excess pore pressure), empty columns when not carried.
const VERSION: u32 = 6;

/// A float stored by its bit pattern (JSON text would not give every value back exactly, and
/// cannot hold infinities).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
struct Bits(u64);

impl From<Real> for Bits {
    fn from(x: Real) -> Self {
        Bits(x.to_bits())
    }
}

impl From<Bits> for Real {
    fn from(b: Bits) -> Self {
        Real::from_bits(b.0)
    }
}

/// The runner's progress at a checkpoint: what it has written and when it writes next.
#[derive(Clone, Debug, Default)]
pub struct RunnerState {
    /// Frames written so far: (time [s], file name).
    pub frames: Vec<(Real, String)>,
    /// Time of the next frame [s].
    pub next_frame: Real,
    /// Time of the next diagnostics row [s].
    pub next_row: Real,
    /// Surface profiles written so far.
    pub profiles_written: usize,
    /// Sum of particles × steps so far.
    pub particle_steps: f64,
    /// Sum of the time steps so far [s].
    pub dt_sum: Real,
    /// Smallest time step so far [s] (infinite before the first step).
    pub dt_min: Real,
    /// Wall time of the stepping loop so far, over every segment of the run [s].
    pub wall_seconds: f64,
    /// Length of `diagnostics.csv` at the checkpoint [bytes]: rows past it, written after the
    /// checkpoint by a run that then stopped, are cut on resume.
    pub diagnostics_bytes: u64,
    /// The diagnostics rows so far, in memory.
    pub series: ProbeSeries,
}

/// A checkpoint read back.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// The scene as run (overrides applied).
    pub scene: Scene,
    /// The scene file it came from.
    pub scene_file: PathBuf,
    /// The simulation's state.
    pub state: SimulationState,
    /// The runner's progress.
    pub runner: RunnerState,
}

/// A checkpoint that cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a complete checkpoint of this format.
    #[error("checkpoint {path} is not usable: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, and what to do.
        reason: String,
    },
}

#[derive(Serialize, Deserialize)]
struct Meta {
    /// For people reading the file: the time it was taken at [s].
    time_s: f64,
    scene: Scene,
    scene_file: String,
    time: Bits,
    step: u64,
    last_dt: Bits,
    bodies_present: Vec<bool>,
    initial_mechanical_energy: Bits,
    energy_floor: Bits,
    max_kinematic_viscosity: Bits,
    periodic_work: Bits,
    open_work: Bits,
    open_crossings: Vec<u64>,
    fluid_lost: u64,
    next_id: u64,
    n_particles: u64,
    runner: RunnerMeta,
}

#[derive(Serialize, Deserialize)]
struct RunnerMeta {
    frames: Vec<(Bits, String)>,
    next_frame: Bits,
    next_row: Bits,
    profiles_written: usize,
    particle_steps: Bits,
    dt_sum: Bits,
    dt_min: Bits,
    wall_seconds: Bits,
    diagnostics_bytes: u64,
    series_rows: u64,
    n_probes: u64,
}

/// FNV-1a, 64 bit: detects a truncated or damaged file (not an adversary).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

struct Encoder(Vec<u8>);

impl Encoder {
    fn u64(&mut self, x: u64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn column<T>(&mut self, values: &[T], mut put: impl FnMut(&mut Vec<u8>, &T)) {
        self.u64(values.len() as u64);
        for v in values {
            put(&mut self.0, v);
        }
    }
    fn reals(&mut self, values: &[Real]) {
        self.column(values, |b, x| b.extend_from_slice(&x.to_le_bytes()));
    }
    fn vectors(&mut self, values: &[Vec2]) {
        self.column(values, |b, v| {
            b.extend_from_slice(&v.x.to_le_bytes());
            b.extend_from_slice(&v.y.to_le_bytes());
        });
    }
}

struct Decoder<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Decoder<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or("the file ends early")?;
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().map_err(|_| "short read")?))
    }
    fn column<T>(&mut self, width: usize, what: &str, get: impl Fn(&[u8]) -> T) -> Result<Vec<T>, String> {
        let n = self.u64()? as usize;
        let bytes = self.take(n.checked_mul(width).ok_or_else(|| format!("column {what} too long"))?)?;
        Ok(bytes.chunks_exact(width).map(get).collect())
    }
    fn reals(&mut self, what: &str) -> Result<Vec<Real>, String> {
        self.column(8, what, |b| Real::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }
    fn vectors(&mut self, what: &str) -> Result<Vec<Vec2>, String> {
        self.column(16, what, |b| {
            let x = Real::from_le_bytes(b[..8].try_into().unwrap_or([0; 8]));
            let y = Real::from_le_bytes(b[8..].try_into().unwrap_or([0; 8]));
            Vec2::new(x, y)
        })
    }
}

/// Writes `checkpoint.bin` into `dir` (through a temporary file and a rename).
pub fn write(
    dir: &Path,
    scene: &Scene,
    scene_file: &Path,
    state: &SimulationState,
    runner: &RunnerState,
) -> Result<PathBuf, CheckpointError> {
    let path = dir.join(FILE_NAME);
    let io = |source| CheckpointError::Io { path: path.clone(), source };
    let p = &state.particles;
    let series = &runner.series;
    let meta = Meta {
        time_s: state.time,
        scene: scene.clone(),
        scene_file: scene_file.display().to_string(),
        time: state.time.into(),
        step: state.step,
        last_dt: state.last_dt.into(),
        bodies_present: state.bodies_present.clone(),
        initial_mechanical_energy: state.initial_mechanical_energy.into(),
        energy_floor: state.energy_floor.into(),
        max_kinematic_viscosity: state.max_kinematic_viscosity.into(),
        periodic_work: state.periodic_work.into(),
        open_work: state.open_work.into(),
        open_crossings: state.open_crossings.clone(),
        fluid_lost: state.fluid_lost,
        next_id: p.next_id(),
        n_particles: p.len() as u64,
        runner: RunnerMeta {
            frames: runner.frames.iter().map(|(t, name)| ((*t).into(), name.clone())).collect(),
            next_frame: runner.next_frame.into(),
            next_row: runner.next_row.into(),
            profiles_written: runner.profiles_written,
            particle_steps: runner.particle_steps.into(),
            dt_sum: runner.dt_sum.into(),
            dt_min: runner.dt_min.into(),
            wall_seconds: runner.wall_seconds.into(),
            diagnostics_bytes: runner.diagnostics_bytes,
            series_rows: series.time.len() as u64,
            n_probes: series.values.len() as u64,
        },
    };
    let json = serde_json::to_vec(&meta).map_err(|e| io(e.into()))?;
    let mut e = Encoder(Vec::with_capacity(json.len() + p.len() * 100 + 64));
    e.0.extend_from_slice(MAGIC);
    e.0.extend_from_slice(&VERSION.to_le_bytes());
    e.u64(json.len() as u64);
    e.0.extend_from_slice(&json);
    e.column(&p.id, |b, id| b.extend_from_slice(&id.0.to_le_bytes()));
    e.column(&p.kind, |b, k| b.push(*k as u8));
    e.column(&p.phase, |b, ph| b.extend_from_slice(&ph.0.to_le_bytes()));
    e.column(&p.body, |b, body| b.extend_from_slice(&body.0.to_le_bytes()));
    e.vectors(&p.position);
    e.vectors(&p.velocity);
    e.reals(&p.pressure);
    e.reals(&p.density);
    e.reals(&p.viscosity);
    e.reals(&p.number_density);
    e.reals(&p.evolved_number_density);
    e.reals(&p.solid_fraction);
    e.reals(&p.pore_pressure);
    e.column(&p.tracer, |b, t| b.push(*t));
    e.vectors(&state.built_at);
    e.reals(&series.time);
    e.reals(&series.kinetic_energy);
    e.reals(&series.max_speed);
    e.column(&series.n_particles, |b, n| b.extend_from_slice(&(*n as u64).to_le_bytes()));
    for values in &series.values {
        e.reals(values);
    }
    let checksum = fnv1a(&e.0);
    e.u64(checksum);
    let tmp = dir.join(format!("{FILE_NAME}.part"));
    {
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&e.0).map_err(io)?;
        // The data must be on disk before the rename makes it the checkpoint.
        f.sync_all().map_err(io)?;
    }
    std::fs::rename(&tmp, &path).map_err(io)?;
    Ok(path)
}

/// Reads the checkpoint in `dir` (or the file `dir` itself).
pub fn read(dir: &Path) -> Result<Checkpoint, CheckpointError> {
    let path = if dir.is_dir() { dir.join(FILE_NAME) } else { dir.to_path_buf() };
    if !path.exists() {
        let reason = if dir.is_dir() {
            "there is no checkpoint in this directory: the run stopped before its first one \
             (see output.checkpoint_interval); start it again"
        } else {
            "no such directory: give the output directory of the run to continue"
        };
        return Err(CheckpointError::Invalid { path, reason: reason.into() });
    }
    let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Io { path: path.clone(), source })?;
    decode(&bytes).map_err(|reason| CheckpointError::Invalid { path, reason })
}

fn decode(bytes: &[u8]) -> Result<Checkpoint, String> {
    if bytes.len() < MAGIC.len() + 4 + 8 + 8 || &bytes[..MAGIC.len()] != MAGIC {
        return Err("not a Silt checkpoint (wrong header)".into());
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let stored = u64::from_le_bytes(tail.try_into().map_err(|_| "short file")?);
    if fnv1a(body) != stored {
        return Err("the checksum does not match: the file is incomplete or damaged; \
                    remove it to start the run again from t = 0"
            .into());
    }
    let version = u32::from_le_bytes(body[MAGIC.len()..MAGIC.len() + 4].try_into().map_err(|_| "short file")?);
    if version != VERSION {
        return Err(format!("format version {version}; this build of silt reads version {VERSION}"));
    }
    let mut d = Decoder { bytes: body, at: MAGIC.len() + 4 };
    let meta_len = d.u64()? as usize;
    let meta: Meta = serde_json::from_slice(d.take(meta_len)?).map_err(|e| format!("metadata: {e}"))?;
    let mut p = Particles::new();
    p.id = d.column(8, "id", |b| ParticleId(u64::from_le_bytes(b.try_into().unwrap_or([0; 8]))))?;
    let kinds = d.column(1, "kind", |b| b[0])?;
    p.kind = kinds
        .into_iter()
        .map(|k| match k {
            0 => Ok(Kind::Fluid),
            1 => Ok(Kind::Wall),
            2 => Ok(Kind::Dummy),
            other => Err(format!("unknown particle kind {other}")),
        })
        .collect::<Result<_, _>>()?;
    p.phase = d.column(2, "phase", |b| PhaseId(u16::from_le_bytes(b.try_into().unwrap_or([0; 2]))))?;
    p.body = d.column(4, "body", |b| BodyId(u32::from_le_bytes(b.try_into().unwrap_or([0; 4]))))?;
    p.position = d.vectors("position")?;
    p.velocity = d.vectors("velocity")?;
    p.pressure = d.reals("pressure")?;
    p.density = d.reals("density")?;
    p.viscosity = d.reals("viscosity")?;
    p.number_density = d.reals("number_density")?;
    // Written empty by a run that does not carry it (no continuity equation).
    let evolved = d.reals("evolved_number_density")?;
    if !evolved.is_empty() {
        p.carry_evolved_number_density();
        p.evolved_number_density = evolved;
    }
    // Written empty by a run without the pore-pressure module.
    let (solid_fraction, pore_pressure) = (d.reals("solid_fraction")?, d.reals("pore_pressure")?);
    if !solid_fraction.is_empty() || !pore_pressure.is_empty() {
        p.carry_pore_state();
        p.solid_fraction = solid_fraction;
        p.pore_pressure = pore_pressure;
    }
    p.tracer = d.column(1, "tracer", |b| b[0])?;
    if !p.columns_consistent() || p.len() as u64 != meta.n_particles {
        return Err("the particle columns have different lengths".into());
    }
    if !p.set_next_id(meta.next_id) {
        return Err("the id counter is not above every particle id".into());
    }
    let built_at = d.vectors("built_at")?;
    let r = &meta.runner;
    let mut series = ProbeSeries {
        time: d.reals("series time")?,
        kinetic_energy: d.reals("series kinetic energy")?,
        max_speed: d.reals("series max speed")?,
        n_particles: d
            .column(8, "series particle count", |b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as usize)?,
        values: Vec::new(),
    };
    for k in 0..r.n_probes {
        series.values.push(d.reals(&format!("probe {k}"))?);
    }
    let rows = r.series_rows as usize;
    let same = |n: usize| n == rows;
    if !(same(series.time.len())
        && same(series.kinetic_energy.len())
        && same(series.max_speed.len())
        && same(series.n_particles.len())
        && series.values.iter().all(|v| same(v.len())))
    {
        return Err("the diagnostics series have different lengths".into());
    }
    if d.at != body.len() {
        return Err(format!("{} bytes left over after the last column", body.len() - d.at));
    }
    let state = SimulationState {
        particles: p,
        time: meta.time.into(),
        step: meta.step,
        last_dt: meta.last_dt.into(),
        bodies_present: meta.bodies_present,
        built_at,
        initial_mechanical_energy: meta.initial_mechanical_energy.into(),
        energy_floor: meta.energy_floor.into(),
        max_kinematic_viscosity: meta.max_kinematic_viscosity.into(),
        periodic_work: meta.periodic_work.into(),
        open_work: meta.open_work.into(),
        open_crossings: meta.open_crossings,
        fluid_lost: meta.fluid_lost,
    };
    let runner = RunnerState {
        frames: r.frames.iter().map(|(t, name)| ((*t).into(), name.clone())).collect(),
        next_frame: r.next_frame.into(),
        next_row: r.next_row.into(),
        profiles_written: r.profiles_written,
        particle_steps: r.particle_steps.into(),
        dt_sum: r.dt_sum.into(),
        dt_min: r.dt_min.into(),
        wall_seconds: r.wall_seconds.into(),
        diagnostics_bytes: r.diagnostics_bytes,
        series,
    };
    Ok(Checkpoint { scene: meta.scene, scene_file: PathBuf::from(meta.scene_file), state, runner })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_scenes() -> Vec<(PathBuf, Scene)> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cases");
        let mut scenes: Vec<(PathBuf, Scene)> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "ron"))
            .map(|p| {
                let scene = silt_scene::load(&p).unwrap();
                (p, scene)
            })
            .collect();
        scenes.sort_by(|a, b| a.0.cmp(&b.0));
        assert!(scenes.len() >= 9);
        scenes
    }

    #[test]
    fn every_shipped_scene_comes_back_exactly_from_the_metadata() {
        for (path, scene) in shipped_scenes() {
            let json = serde_json::to_vec(&scene).unwrap();
            let back: Scene = serde_json::from_slice(&json).unwrap();
            assert!(back == scene, "{} changed in the round trip", path.display());
        }
    }

    #[test]
    fn a_channel_with_open_boundaries_resumes_bit_for_bit() {
        // Saved mid-run, with particles created and deleted since the start and the inlet
        // columns part-way between two creations: the next 400 steps (several creations and
        // deletions) match the uninterrupted run.
        let (path, scene) = shipped_scenes().into_iter().find(|(p, _)| p.ends_with("channel_inflow.ron")).unwrap();
        let mut sim = scene.build().unwrap().simulation;
        for _ in 0..700 {
            sim.step().unwrap();
        }
        assert!(sim.open_crossings().iter().all(|&c| c > 0), "{:?}", sim.open_crossings());
        let runner = RunnerState { dt_min: Real::INFINITY, ..RunnerState::default() };
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), &scene, &path, &sim.state(), &runner).unwrap();
        let back = read(dir.path()).unwrap();
        assert_eq!(back.state.open_crossings, sim.open_crossings());
        assert_eq!(back.state.open_work.to_bits(), sim.state().open_work.to_bits());
        let mut resumed = scene.build().unwrap().simulation;
        resumed.restore(back.state).unwrap();
        for _ in 0..400 {
            sim.step().unwrap();
            resumed.step().unwrap();
        }
        assert_eq!(sim.particles.id, resumed.particles.id);
        assert_eq!(sim.particles.position, resumed.particles.position);
        assert_eq!(sim.particles.kind, resumed.particles.kind);
        assert_eq!(sim.open_crossings(), resumed.open_crossings());
    }

    #[test]
    fn a_state_comes_back_bit_for_bit_and_damage_is_refused() {
        let (path, scene) = shipped_scenes().into_iter().find(|(p, _)| p.ends_with("submarine_landslide.ron")).unwrap();
        let scene = scene.with_particle_spacing(0.05);
        let mut sim = scene.build().unwrap().simulation;
        for _ in 0..5 {
            sim.step().unwrap();
        }
        let mut state = sim.state();
        // The pore state's columns come back too (this scene does not carry them itself).
        state.particles.carry_pore_state();
        for (k, (phi, p)) in
            state.particles.solid_fraction.iter_mut().zip(&mut state.particles.pore_pressure).enumerate()
        {
            (*phi, *p) = (0.5 + 1e-4 * k as Real, -3.0 * k as Real);
        }
        let runner = RunnerState {
            frames: vec![(0.0, "frame_00000.vtu".into())],
            next_frame: 0.1,
            next_row: 0.002,
            profiles_written: 1,
            particle_steps: 123.0,
            dt_sum: 1e-3,
            dt_min: Real::INFINITY,
            wall_seconds: 0.5,
            diagnostics_bytes: 77,
            series: ProbeSeries {
                time: vec![0.0, 0.1],
                values: vec![vec![Real::NAN, 1.0]; scene.probes.len()],
                kinetic_energy: vec![0.0, 0.3],
                max_speed: vec![0.0, 1.0 / 3.0],
                n_particles: vec![10, 10],
            },
        };
        let dir = tempfile::tempdir().unwrap();
        let file = write(dir.path(), &scene, &path, &state, &runner).unwrap();
        let back = read(dir.path()).unwrap();
        assert!(back.scene == scene);
        let (a, b) = (&state.particles, &back.state.particles);
        assert_eq!(a.id, b.id);
        assert_eq!(a.kind, b.kind);
        assert_eq!(a.phase, b.phase);
        assert_eq!(a.body, b.body);
        assert_eq!(a.position, b.position);
        assert_eq!(a.velocity, b.velocity);
        assert_eq!(a.pressure, b.pressure);
        assert_eq!(a.density, b.density);
        assert_eq!(a.viscosity, b.viscosity);
        assert_eq!(a.number_density, b.number_density);
        assert_eq!(a.carries_evolved_number_density(), b.carries_evolved_number_density());
        assert_eq!(a.evolved_number_density.len(), b.evolved_number_density.len());
        assert_eq!(a.carries_pore_state(), b.carries_pore_state());
        let same =
            |x: &[Real], y: &[Real]| x.len() == y.len() && x.iter().zip(y).all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same(&a.solid_fraction, &b.solid_fraction) && same(&a.pore_pressure, &b.pore_pressure));
        assert!(
            a.evolved_number_density.iter().zip(&b.evolved_number_density).all(|(x, y)| x.to_bits() == y.to_bits())
        );
        assert_eq!(a.tracer, b.tracer);
        assert_eq!(a.next_id(), b.next_id());
        assert_eq!(state.built_at, back.state.built_at);
        assert_eq!(
            (state.time, state.step, state.last_dt, state.periodic_work, state.max_kinematic_viscosity),
            (
                back.state.time,
                back.state.step,
                back.state.last_dt,
                back.state.periodic_work,
                back.state.max_kinematic_viscosity
            )
        );
        assert_eq!(state.bodies_present, back.state.bodies_present);
        assert_eq!(back.runner.frames, runner.frames);
        assert_eq!(back.runner.dt_min, Real::INFINITY);
        assert_eq!(back.runner.series.max_speed, runner.series.max_speed);
        assert!(back.runner.series.values[0][0].is_nan());

        // Restored into a fresh build, the next steps match the original's bit for bit.
        let mut resumed = scene.build().unwrap().simulation;
        resumed.restore(back.state).unwrap();
        for _ in 0..5 {
            sim.step().unwrap();
            resumed.step().unwrap();
        }
        assert_eq!(sim.particles.position, resumed.particles.position);
        assert_eq!(sim.particles.pressure, resumed.particles.pressure);
        assert_eq!(sim.time, resumed.time);

        let bytes = std::fs::read(&file).unwrap();
        for damaged in [bytes[..bytes.len() - 1].to_vec(), bytes[..100].to_vec(), {
            let mut b = bytes.clone();
            b[bytes.len() / 2] ^= 1;
            b
        }] {
            std::fs::write(&file, &damaged).unwrap();
            let err = read(dir.path()).unwrap_err().to_string();
            assert!(err.contains("checkpoint.bin"), "{err}");
        }
        std::fs::write(&file, b"not a checkpoint").unwrap();
        assert!(read(dir.path()).unwrap_err().to_string().contains("wrong header"));
    }
}
