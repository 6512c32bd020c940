//! Scene loading: every shipped case builds, and bad input names the file, the field and the
//! position.

use silt_pressure::Method;
use silt_scene::{SceneError, load, parse};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn dam_break_text() -> String {
    std::fs::read_to_string(root().join("cases/dam_break.ron")).unwrap()
}

fn parse_err(text: &str) -> SceneError {
    parse(text, Path::new("test.ron")).unwrap_err()
}

#[test]
fn every_shipped_case_loads_and_builds() {
    let mut n = 0;
    for entry in std::fs::read_dir(root().join("cases")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ron") {
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(text.starts_with("//"), "{} must open with a comment saying what it models", path.display());
            let scene = load(&path).unwrap_or_else(|e| panic!("{e}"));
            // Build coarsely: this checks sampling and setup, not the physics.
            let coarse = scene.with_particle_spacing(scene.particle_spacing * 2.0);
            let built = coarse.build().unwrap_or_else(|e| panic!("{}: {}: {}", path.display(), e.field, e.message));
            assert!(built.derived.n_fluid > 0 && built.derived.n_wall > 0);
            n += 1;
        }
    }
    assert!(n >= 2);
}

#[test]
fn dam_break_counts_and_constants() {
    let scene = load(&root().join("cases/dam_break.ron")).unwrap();
    let built = scene.build().unwrap();
    let d = &built.derived;
    // A 1 m × 2 m column at l0 = 0.02 m holds 50 × 100 particles.
    assert_eq!(d.n_fluid, 5000);
    // n0 of r_e/r − 1 at r_e = 2.1 l0 (4 neighbours at l0, √2 l0 and 2 l0 each).
    let n0 = 4.0 * 1.1 + 4.0 * (2.1 / 2f64.sqrt() - 1.0) + 4.0 * 0.05;
    assert!((d.n0 - n0).abs() < 1e-12);
    assert!((d.sound_speed.unwrap() - 63.0).abs() < 1e-9, "c0 = 10 × 6.3 m/s");
}

#[test]
fn a_typo_in_a_field_name_names_the_field_and_position() {
    let text = dam_break_text().replace("particle_spacing:", "particle_spaceing:");
    let e = parse_err(&text);
    assert_eq!(e.field.as_deref(), Some("particle_spaceing"));
    assert!(e.message.contains("particle_spacing"), "lists the expected fields: {}", e.message);
    let line = text.lines().position(|l| l.contains("particle_spaceing")).unwrap() + 1;
    assert_eq!(e.line, Some(line));
    assert!(e.to_string().starts_with(&format!("test.ron:{line}:")));
}

#[test]
fn a_negative_spacing_names_the_field_and_range() {
    let text = dam_break_text().replace("particle_spacing: 0.02", "particle_spacing: -0.02");
    let e = parse_err(&text);
    assert_eq!(e.field.as_deref(), Some("particle_spacing"));
    assert!(e.message.contains("> 0"), "{}", e.message);
    assert_eq!(e.line, Some(text.lines().position(|l| l.contains("particle_spacing: -0.02")).unwrap() + 1));
}

#[test]
fn text_that_is_not_ron_gives_a_position() {
    let e = parse_err("this is { not a scene");
    assert!(e.line.is_some() && e.column.is_some());
    assert!(e.to_string().starts_with("test.ron:1:"));
}

#[test]
fn out_of_range_values_are_rejected_with_their_field() {
    let cases = [
        ("density: 1000.0", "density: -1000.0", "fluids[0].density"),
        ("Spacings(2.1)", "Spacings(0.8)", "influence_radius"),
        ("max: (1.0, 2.0)", "max: (5.0, 2.0)", "regions[0].shape"),
        ("end_time: 1.0", "end_time: 0.0", "end_time"),
        ("fluid: \"water\"", "fluid: \"oil\"", "regions[0].fluid"),
        ("viscosity: 1.0e-3", "viscosity: -1.0", "fluids[0].viscosity"),
        (
            "diagnostics_interval: Some(0.002))",
            "diagnostics_interval: Some(0.002), velocity_profiles: Some(interval: 0.0))",
            "output.velocity_profiles.interval",
        ),
        (
            "diagnostics_interval: Some(0.002))",
            "diagnostics_interval: Some(0.002), velocity_profiles: Some(interval: 0.1, start: -1.0))",
            "output.velocity_profiles.start",
        ),
    ];
    for (from, to, field) in cases {
        let text = dam_break_text().replace(from, to);
        assert_ne!(text, dam_break_text(), "replacement {from} must apply");
        let e = parse_err(&text);
        assert_eq!(e.field.as_deref(), Some(field), "{e}");
        assert!(e.line.is_some(), "{e}");
    }
}

#[test]
fn a_missing_file_is_an_error_not_a_panic() {
    let e = load(Path::new("/nonexistent/scene.ron")).unwrap_err();
    assert!(e.message.contains("cannot read"));
}

#[test]
fn switching_to_ppe_picks_its_gradient_and_leaves_out_artificial_viscosity() {
    use silt_coupling::PressureGradient;
    let scene = load(&root().join("cases/dam_break.ron")).unwrap();
    assert_eq!(scene.effective_pressure_gradient(), PressureGradient::Conservative);
    assert!(scene.physics.artificial_viscosity.settings().is_some(), "the WC scene has it");
    let ppe = scene.with_pressure_method(Method::Ppe).unwrap();
    assert_eq!(ppe.method(), Method::Ppe);
    // The default PPE system is the one consistent with the conservative gradient.
    assert_eq!(ppe.effective_pressure_gradient(), PressureGradient::Conservative);
    // Artificial viscosity is the WC pressure's stabiliser: the PPE run goes without it.
    assert_eq!(ppe.physics.artificial_viscosity, silt_scene::ArtificialViscosity::Off);
    // A PPE scene that asks for it needs a signal speed (it has no sound speed of its own).
    let mut with_viscosity = ppe.clone();
    with_viscosity.physics.artificial_viscosity = scene.physics.artificial_viscosity;
    if let silt_scene::ArtificialViscosity::Monaghan1992(s) = &mut with_viscosity.physics.artificial_viscosity {
        s.signal_speed = None;
    }
    let e = with_viscosity.validate().unwrap_err();
    assert_eq!(e.field, "physics.artificial_viscosity.signal_speed", "{}", e.message);
    // At rest Δt is the scene's flow CFL number (0.4) on the expected flow speed, 6.3 m/s, at
    // whatever spacing the copy runs (a refinement run takes its own step, in either order of
    // the two conversions), unless gravity's limit is the stricter.
    assert_eq!(ppe.time_step.flow_cfl, 0.4);
    assert_eq!(ppe.time_step.max_dt, None);
    assert_eq!(ppe.time_step.flow_speed_floor, Some(6.3));
    for l0 in [0.04, 0.02] {
        let first_dt = |s: &silt_scene::Scene| s.build().unwrap().simulation.next_dt();
        let converted_first = first_dt(&ppe.with_particle_spacing(l0));
        let refined_first = first_dt(&scene.with_particle_spacing(l0).with_pressure_method(Method::Ppe).unwrap());
        let expected = (0.4 * l0 / 6.3).min(ppe.time_step.force * (l0 / 9.81).sqrt());
        assert!(
            (converted_first - expected).abs() < 1e-12 * expected,
            "l0 {l0}: {converted_first} s, expected {expected} s"
        );
        assert_eq!(converted_first, refined_first, "l0 {l0}");
    }
    ppe.validate().unwrap();
    // The λ-Laplacian system goes with the eq. 4 gradient.
    let mut laplacian = ppe.clone();
    if let silt_pressure::PressureScheme::Implicit(p) = &mut laplacian.pressure {
        p.system = silt_pressure::System::Laplacian;
    }
    assert_eq!(laplacian.effective_pressure_gradient(), PressureGradient::MinStabilised);
    assert!(ppe.with_pressure_method(Method::Wc).is_err(), "a PPE scene has no sound speed to switch back with");
    assert_eq!("sph".parse::<Method>().unwrap_err().to_string(), "unknown pressure method `sph`: use `wc` or `ppe`");
}

#[test]
fn a_wc_scene_gives_the_parameters_it_runs_with_under_ppe() {
    use silt_pressure::{ConsistentIteration, PressureScheme, Source, System};
    // The landslide's own: MPRGP on the mixed source.
    let scene = load(&root().join("cases/submarine_landslide.ron")).unwrap();
    let PressureScheme::Implicit(p) = scene.with_pressure_method(Method::Ppe).unwrap().pressure else {
        panic!("switched to PPE")
    };
    assert_eq!(p.source, Source::Mixed { density_weight: 0.05 });
    assert!(matches!(p.system, System::Consistent { iteration: ConsistentIteration::Proportioning, .. }));
    // The dam break's own: the default iteration to the peers' tolerance.
    let dam_break = load(&root().join("cases/dam_break.ron")).unwrap();
    let PressureScheme::Implicit(p) = dam_break.with_pressure_method(Method::Ppe).unwrap().pressure else {
        panic!("switched to PPE")
    };
    let system = System::Consistent {
        density_tolerance: 1e-3,
        max_density_error: 0.01,
        max_iterations: 200,
        iteration: ConsistentIteration::Chebyshev,
    };
    assert_eq!(p, silt_pressure::PpeParams { system, ..Default::default() });
    // Without them, the defaults.
    let lobovsky = load(&root().join("cases/dam_break_lobovsky.ron")).unwrap();
    let PressureScheme::Implicit(p) = lobovsky.with_pressure_method(Method::Ppe).unwrap().pressure else {
        panic!("switched to PPE")
    };
    assert_eq!(p, silt_pressure::PpeParams::default());
    // The landslide with `from` replaced by `to` is refused at `field`, saying `why`.
    let refused = |from: &str, to: &str, field: &str, why: &str| {
        let text = std::fs::read_to_string(root().join("cases/submarine_landslide.ron")).unwrap();
        assert!(text.contains(from), "{from}");
        let e = parse_err(&text.replace(from, to));
        assert_eq!(e.field.as_deref(), Some(field), "{e}");
        assert!(e.message.contains(why), "{}", e.message);
    };
    // A scene that is already PPE gives them in `pressure`: `ppe` beside it is refused, by name.
    refused(
        "pressure: WeaklyCompressible(sound_speed: FromMaxSpeed(5.6)),",
        "pressure: Implicit(),",
        "ppe",
        "already Implicit",
    );
    // Its values are checked as `pressure`'s are, under its own name.
    refused("density_tolerance: 1.0e-5", "density_tolerance: 0.0", "ppe.system", "0 < density_tolerance < 1");
    refused(
        "density_tolerance: 1.0e-5",
        "density_tolerance: 1.0e-5, max_density_error: 1.0e-6",
        "ppe.system.max_density_error",
        "cannot be below the mean's tolerance",
    );
}

#[test]
fn the_pore_pressure_module_is_listed_and_its_mistakes_are_named() {
    let path = root().join("cases/submerged_collapse_dense.ron");
    let scene = load(&path).unwrap();
    let built = scene.build().unwrap();
    let listed = &built.derived.modules;
    assert!(listed.iter().any(|m| m.starts_with("pore pressure and dilatancy: beads")), "{listed:?}");
    assert!(built.simulation.particles.carries_pore_state());
    // A scene without it carries no pore columns.
    let dam_break = load(&root().join("cases/dam_break.ron")).unwrap().build().unwrap();
    assert!(!dam_break.simulation.particles.carries_pore_state());
    let text = std::fs::read_to_string(&path).unwrap();
    let refused = |from: &str, to: &str, field: &str, why: &str| {
        assert!(text.contains(from), "{from}");
        let e = parse_err(&text.replace(from, to));
        assert_eq!(e.field.as_deref(), Some(field), "{e}");
        assert!(e.message.contains(why), "{}", e.message);
    };
    refused("sediment: \"beads\"", "sediment: \"sand\"", "physics.pore_pressure.sediment", "not one of the fluids");
    refused("sediment: \"beads\"", "sediment: \"liquid\"", "physics.pore_pressure.sediment", "granular one");
    refused(
        "friction_pressure: Effective(pore_fluid: \"liquid\"),",
        "",
        "physics.friction_pressure",
        "needs the submerged form",
    );
    refused("initial_fraction: 0.6", "initial_fraction: 1.2", "physics.pore_pressure.initial_fraction", "(0, 1)");
    refused("compressibility: 1.0e-4", "compressibility: 0.0", "physics.pore_pressure.compressibility", "> 0");
    refused("dilatancy: 20.0", "dilatancy: -1.0", "physics.pore_pressure.dilatancy", "≥ 0");
    // A pore-pressure probe needs the module.
    let start = text.find("        pore_pressure: Some(").unwrap();
    let end = start + text[start..].find("        ),\n").unwrap() + "        ),\n".len();
    let without = format!("{}{}", &text[..start], &text[end..]);
    let e = parse_err(&without);
    assert_eq!(e.field.as_deref(), Some("probes[1]"), "{e}");
    assert!(e.message.contains("needs physics.pore_pressure"), "{}", e.message);
}

#[test]
fn the_splitting_refuses_what_it_cannot_take_by_field() {
    // Without the dam break's own `ppe` line: each case below gives its own.
    let own_ppe = dam_break_text().lines().find(|l| l.starts_with("    ppe: ")).map(|l| format!("{l}\n")).unwrap();
    let text = dam_break_text().replace(&own_ppe, "");
    assert!(text.contains("    splitting: Incremental,"), "the dam break is incremental");
    let with = |splitting: &str, extra: &str| {
        text.replace("    splitting: Incremental,", &format!("    splitting: {splitting},\n{extra}"))
    };
    // The λ-Laplacian PPE has no incremental form.
    let e = parse_err(&with("Incremental", "    ppe: Some(system: Laplacian),"));
    assert_eq!(e.field.as_deref(), Some("ppe.system"), "{e}");
    assert!(e.message.contains("λ-Laplacian"), "{}", e.message);
    // The relaxed splitting takes it, and its α must lie in [0, 1].
    parse(&with("Relaxed(alpha: 0.5)", "    ppe: Some(system: Laplacian),"), Path::new("test.ron")).unwrap();
    let e = parse_err(&with("Relaxed(alpha: 1.5)", ""));
    assert_eq!(e.field.as_deref(), Some("splitting"), "{e}");
    assert!(e.message.contains("[0, 1]"), "{}", e.message);
}

#[test]
fn a_water_level_gauge_reads_the_standing_water_not_a_drop_above_it() {
    // The hydrostatic tank as built (0.5 m of water on the lattice): a gauge over one of its
    // columns reads the top of that column; a drop put 0.25 m above the water, in the same
    // column, leaves the reading alone.
    let scene = load(&root().join("cases/hydrostatic.ron")).unwrap().with_particle_spacing(0.02);
    let mut sim = scene.build().unwrap().simulation;
    let fluid: Vec<usize> =
        (0..sim.particles.len()).filter(|&i| sim.particles.kind[i] == silt_particles::Kind::Fluid).collect();
    let gauge_x = sim.particles.position[fluid[fluid.len() / 2]].x;
    let gauge = silt_coupling::Probe::WaterLevel { x: gauge_x };
    let level = gauge.evaluate(&sim);
    assert!((level - 0.5).abs() < 1e-9, "the column's top is the water's, 0.5 m: read {level}");
    let drop = fluid[0];
    sim.particles.position[drop] = silt_math::vec2(gauge_x, 0.75);
    let with_drop = gauge.evaluate(&sim);
    assert_eq!(with_drop, level, "a drop 0.25 m above the water moved the reading to {with_drop}");
}
