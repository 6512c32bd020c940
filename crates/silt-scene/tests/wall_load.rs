//! The wall-load sensor (`Probe::WallLoad`): the force the fluid's pressure pairs put on a wall,
//! per unit length, on the hydrostatic tank.

use silt_coupling::Probe;
use silt_particles::Kind;
use silt_scene::{load, parse};
use std::path::{Path, PathBuf};

fn hydrostatic_text() -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../cases/hydrostatic.ron");
    std::fs::read_to_string(path).unwrap()
}

fn floor_sensor(half_width: f64) -> Probe {
    Probe::WallLoad { point: (0.5, 0.0), normal: (0.0, 1.0), half_width }
}

#[test]
fn a_uniform_pressure_on_the_lattice_loads_the_wall_with_itself() {
    // With every layer carrying the pressure (extrapolated walls), the pair-antisymmetric
    // gradient's pairs across the wall's surface sum, per column, to exactly p l0 on the square
    // lattice (s0's pairs split evenly between x and y): the load is the pressure, whatever the
    // sensor's width, where a wrong sign, a missing layer or a wrong column count would not be.
    let text = hydrostatic_text().replace(
        "pressure: WeaklyCompressible(sound_speed: FromMaxSpeed(3.13)),",
        "pressure: WeaklyCompressible(sound_speed: FromMaxSpeed(3.13), wall_pressure: Extrapolated),",
    );
    assert!(text.contains("wall_pressure: Extrapolated"), "the hydrostatic scene's pressure line changed");
    let scene = parse(&text, Path::new("hydrostatic.ron")).unwrap().with_particle_spacing(0.02);
    let mut sim = scene.build().unwrap().simulation;
    let pressure = 1234.5;
    sim.particles.pressure.iter_mut().for_each(|p| *p = pressure);
    for half_width in [0.0, 0.01, 0.05, 0.2] {
        let read = floor_sensor(half_width).evaluate(&sim);
        assert!((read / pressure - 1.0).abs() < 1e-9, "half width {half_width} m: read {read} Pa for {pressure}");
    }
    // The side wall, read with its own normal.
    let side = Probe::WallLoad { point: (1.0, 0.25), normal: (-1.0, 0.0), half_width: 0.05 }.evaluate(&sim);
    assert!((side / pressure - 1.0).abs() < 1e-9, "side wall: read {side} Pa");
}

#[test]
fn the_settled_tank_puts_its_weight_on_the_floor() {
    // WC at l0 = 0.05 m (20 × 10 fluid particles), settled for 1 s after the gravity ramp: the
    // floor carries ρgH through the pairs (measured 0.01 % off), where the kernel-averaged
    // pressure probe reads the pressure field by the wall, whose bias scales as 1/c0² (1.0 %
    // low at l0 = 0.025 m, 0.26 % with c0 doubled).
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../cases/hydrostatic.ron");
    let scene = load(&path).unwrap().with_particle_spacing(0.05);
    let mut sim = scene.build().unwrap().simulation;
    let fluid = (0..sim.particles.len()).filter(|&i| sim.particles.kind[i] == Kind::Fluid).count();
    assert_eq!(fluid, 200, "0.5 m of water, 1 m wide, at 0.05 m");
    let weight_per_length = 1000.0 * 9.81 * 0.5;
    let sensor = floor_sensor(0.1);
    let (mut sum, mut samples) = (0.0, 0);
    while sim.time < 1.5 {
        sim.step().unwrap();
        if sim.time > 1.0 {
            sum += sensor.evaluate(&sim);
            samples += 1;
        }
    }
    let mean = sum / samples as f64;
    assert!(
        (mean / weight_per_length - 1.0).abs() < 0.002,
        "floor load {mean} Pa against ρgH = {weight_per_length} Pa"
    );
}
