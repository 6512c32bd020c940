//! The `silt` command end to end: exit codes, outputs and diagnoses.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn silt(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_silt")).args(args).current_dir(root()).output().unwrap()
}

fn write_scene(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.display().to_string()
}

fn dam_break() -> String {
    std::fs::read_to_string(root().join("cases/dam_break.ron")).unwrap()
}

#[test]
fn bad_input_exits_2_with_the_field_or_position() {
    let dir = tempfile::tempdir().unwrap();
    let typo = write_scene(dir.path(), "typo.ron", &dam_break().replace("end_time:", "end_tme:"));
    let negative =
        write_scene(dir.path(), "neg.ron", &dam_break().replace("particle_spacing: 0.02", "particle_spacing: -0.02"));
    let garbage = write_scene(dir.path(), "garbage.ron", "<xml>not a scene</xml>");
    for (scene, expect) in [(&typo, "end_tme"), (&negative, "particle_spacing"), (&garbage, "garbage.ron:1:")] {
        for command in ["run", "check"] {
            let out = silt(&[command, scene]);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{command} {scene}: {stderr}");
            assert!(stderr.contains(expect), "{command} {scene}: {stderr}");
            assert!(!stderr.contains("panicked"), "{stderr}");
        }
    }
}

#[test]
fn check_prints_derived_quantities() {
    let out = silt(&["check", "cases/dam_break.ron"]);
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for word in ["5000 fluid", "n0", "lambda", "sound speed c0   63.000", "memory", "modules          pressure: wc"] {
        assert!(stdout.contains(word), "missing {word}: {stdout}");
    }
    // The advice comes from the shipped accuracy–cost data: the dam break's own chart metric
    // (the mean front error, beside the peers') is reported without a tolerance since issue 14,
    // so a case of the same rheology whose metric met its tolerance advises.
    assert!(stdout.contains("spacing advice   the validated case `"), "{stdout}");
    assert!(stdout.contains("(wc, Newtonian) met "), "{stdout}");
    assert!(!stdout.contains("warning"), "{stdout}");
}

#[test]
fn check_warns_where_a_scene_asks_for_more_than_it_uses() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("cases/two_layer_rest.ron")).unwrap();
    // Both layers water: the sediment (μ(I)) has no particle, and the effective friction
    // pressure has nothing to act on.
    let text = text.replace("(fluid: \"sediment\", shape:", "(fluid: \"water\", shape:");
    let scene = write_scene(dir.path(), "unused.ron", &text);
    let out = silt(&["check", &scene]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("warning: fluids[1] `sediment` has no particle"), "{stdout}");
    assert!(stdout.contains("warning: physics.friction_pressure is Effective"), "{stdout}");
    let modules = stdout.lines().find(|l| l.starts_with("modules")).unwrap();
    assert!(!modules.contains("μ(I)") && !modules.contains("friction"), "not modules when unused: {modules}");
}

#[test]
fn the_pressure_method_can_be_switched_from_the_command_line() {
    let out = silt(&["check", "cases/dam_break.ron", "--pressure", "ppe"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("pressure         ppe") && !stdout.contains("sound speed"), "{stdout}");
    let out = silt(&["check", "cases/dam_break.ron", "--pressure", "sph"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_short_run_writes_frames_series_diagnostics_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let out = silt(&[
        "run",
        "cases/hydrostatic.ron",
        "--out",
        out_dir.to_str().unwrap(),
        "--spacing",
        "0.05",
        "--end-time",
        "0.02",
        "-q",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "done");
    assert_eq!(summary["pressure_method"], "wc");
    assert!((summary["simulated_time"].as_f64().unwrap() - 0.02).abs() < 1e-3);
    // The heap held at the end is the set-up estimate grown by the step's scratch (WC keeps no
    // solver cache beyond two columns): measured 1.22 times it on the dam break.
    let at_end = summary["memory_bytes_per_particle_at_end"].as_f64().unwrap();
    let estimate = summary["derived"]["memory_bytes_per_particle"].as_f64().unwrap();
    assert!(
        at_end >= estimate && at_end < 1.5 * estimate,
        "{at_end} bytes per particle at the end, {estimate} estimated"
    );
    let pvd = std::fs::read_to_string(out_dir.join("hydrostatic.pvd")).unwrap();
    assert!(pvd.contains("frame_00000.vtu") && pvd.contains("<Collection>"));
    let frames = std::fs::read_dir(&out_dir)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "vtu"))
        .count();
    assert!(frames >= 2);
    let csv = std::fs::read_to_string(out_dir.join("diagnostics.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("time_s,dt_s,n_particles") && header.contains("probe0_pressure_pa"));
    assert!(csv.lines().count() > 3);
}

#[test]
fn a_diverging_run_exits_3_and_keeps_the_last_good_state() {
    let dir = tempfile::tempdir().unwrap();
    // A sound speed of 0.5 m/s with the CFL number at 1 lets the column collapse into itself.
    let text = dam_break()
        .replace("FromMaxSpeed(6.3)", "Given(0.5)")
        .replace("    time_step: (flow_cfl: 0.4),", "    time_step: (flow_cfl: 0.4, cfl: 1.0),");
    assert!(text.contains("cfl: 1.0"), "the dam break's time_step line changed");
    let scene = write_scene(dir.path(), "unstable.ron", &text);
    let out_dir = dir.path().join("out");
    let out = silt(&["run", &scene, "--out", out_dir.to_str().unwrap(), "--spacing", "0.05", "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("diverged at step") && stderr.contains("worst particle"), "{stderr}");
    assert!(out_dir.join("last_good.vtu").is_file());
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "diverged");
    assert!(summary["diagnosis"]["step"].as_u64().is_some());
    assert!(!stderr.contains("panicked"));
    // Each failing step was taken again with half its time step (three times at most) before
    // the run stopped; some passed so, and the run got further than with none taken again.
    assert!(stderr.contains("also at 1/8 of the time step, halved 3 times"), "{stderr}");
    let halved = summary["steps_halved"].as_u64().unwrap();
    assert!(halved >= 1, "no step passed at a halved time step");
    let reached = summary["simulated_time"].as_f64().unwrap();
    let once = text.replace("cfl: 1.0),", "cfl: 1.0),\n    health: (max_step_halvings: 0),");
    let scene = write_scene(dir.path(), "unstable_once.ron", &once);
    let out_dir = dir.path().join("once");
    let out = silt(&["run", &scene, "--out", out_dir.to_str().unwrap(), "--spacing", "0.05", "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(!stderr.contains("halved"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps_halved"], 0);
    let stopped = summary["simulated_time"].as_f64().unwrap();
    assert!(stopped < reached, "without halving the run stopped at {stopped} s, with it at {reached} s");
}

#[test]
fn frames_are_bit_identical_with_one_and_two_threads_and_across_runs() {
    // The two-phase landslide, coarse, for 30 steps: every frame byte must match.
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: &str, name: &str| {
        let out_dir = dir.path().join(name);
        let out = Command::new(env!("CARGO_BIN_EXE_silt"))
            .args(["run", "cases/submarine_landslide.ron", "--spacing", "0.04", "--max-steps", "30", "-q", "--out"])
            .arg(&out_dir)
            .env("RAYON_NUM_THREADS", threads)
            .current_dir(root())
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let mut frames: Vec<PathBuf> = std::fs::read_dir(&out_dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "vtu"))
            .collect();
        frames.sort();
        assert!(!frames.is_empty());
        frames.iter().map(|f| std::fs::read(f).unwrap()).collect::<Vec<_>>()
    };
    let one = run("1", "one");
    let two = run("2", "two");
    let again = run("2", "again");
    assert!(one == two, "1 and 2 threads differ");
    assert!(two == again, "two runs with 2 threads differ");
}

/// Every output file of a run directory but the summary (wall times) and the checkpoint.
fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            !name.starts_with("summary") && !name.starts_with("checkpoint")
        })
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    files.sort();
    files
}

#[test]
fn a_run_stopped_by_sigterm_or_killed_resumes_to_bit_identical_output() {
    // The two-phase landslide (μ(I), effective pressure, implicit viscosity), coarse, 0.3 s of
    // about 2,100 WC steps: several seconds, so that the signals arrive mid-run.
    let dir = tempfile::tempdir().unwrap();
    let common = ["--spacing", "0.04", "--end-time", "0.3", "-q", "--out"];
    let start = |scene: &str, out_dir: &Path, threads: &str| {
        Command::new(env!("CARGO_BIN_EXE_silt"))
            .arg("run")
            .arg(scene)
            .args(common)
            .arg(out_dir)
            .env("RAYON_NUM_THREADS", threads)
            .current_dir(root())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let resume = |out_dir: &Path, threads: &str| {
        Command::new(env!("CARGO_BIN_EXE_silt"))
            .args(["run", "-q", "--resume"])
            .arg(out_dir)
            .env("RAYON_NUM_THREADS", threads)
            .current_dir(root())
            .output()
            .unwrap()
    };
    let whole = dir.path().join("whole");
    let out = start("cases/submarine_landslide.ron", &whole, "2").wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let reference = outputs(&whole);
    assert!(reference.iter().filter(|(n, _)| n.ends_with(".vtu")).count() >= 6);

    // SIGTERM: the run stops after its current step with a checkpoint (exit 4); resumed on
    // one thread instead of two.
    let stopped = dir.path().join("stopped");
    let child = start("cases/submarine_landslide.ron", &stopped, "2");
    std::thread::sleep(std::time::Duration::from_millis(1200));
    let signal = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(signal.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "the run should have been interrupted: {stderr}");
    assert!(stderr.contains("silt run --resume"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(stopped.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "interrupted");
    let stopped_at = summary["simulated_time"].as_f64().unwrap();
    assert!(stopped_at > 0.0 && stopped_at < 0.3, "stopped at {stopped_at} s");
    let out = resume(&stopped, "1");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(outputs(&stopped) == reference, "the run resumed after SIGTERM differs from the uninterrupted one");

    // SIGKILL between periodic checkpoints: the rows and frames written after the last
    // checkpoint are redone, and nothing of the killed run's tail survives.
    let text = std::fs::read_to_string(root().join("cases/submarine_landslide.ron")).unwrap();
    assert!(text.contains("output: ("));
    let scene = write_scene(dir.path(), "often.ron", &text.replace("output: (", "output: (checkpoint_interval: 0.3, "));
    let killed = dir.path().join("killed");
    let mut child = start(&scene, &killed, "2");
    std::thread::sleep(std::time::Duration::from_millis(1500));
    child.kill().unwrap();
    assert!(!child.wait().unwrap().success(), "the run should have been killed");
    assert!(killed.join("checkpoint.bin").is_file(), "no periodic checkpoint in 1.5 s");
    let out = resume(&killed, "2");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The scene file differs (checkpoint_interval), not the output.
    assert!(outputs(&killed) == reference, "the run resumed after SIGKILL differs from the uninterrupted one");
}

#[test]
fn a_damaged_checkpoint_is_refused_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let out = silt(
        &["run", "cases/dam_break.ron", "--spacing", "0.05", "--max-steps", "20", "-q", "--out"]
            .iter()
            .copied()
            .chain([out_dir.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let path = out_dir.join("checkpoint.bin");
    let bytes = std::fs::read(&path).unwrap();
    // Cut short (killed mid-write without the rename), then one byte changed.
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let out = silt(&["run", "--resume", out_dir.to_str().unwrap(), "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("checksum") && stderr.contains("checkpoint.bin"), "{stderr}");
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 3] ^= 0x10;
    std::fs::write(&path, &flipped).unwrap();
    let out = silt(&["run", "--resume", out_dir.to_str().unwrap(), "-q"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    // No checkpoint at all.
    std::fs::remove_file(&path).unwrap();
    let out = silt(&["run", "--resume", out_dir.to_str().unwrap(), "-q"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no checkpoint"), "{stderr}");
}

/// A build without MPI started by a launcher on several processes stops with a clear error
/// (each process would otherwise run the whole scene into the same directory), and writes
/// nothing. (This test binary is the default build, without the feature `mpi`.)
#[test]
#[cfg(not(feature = "mpi"))]
fn a_build_without_mpi_refuses_to_run_on_several_processes() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let out = Command::new(env!("CARGO_BIN_EXE_silt"))
        .args(["run", "cases/dam_break.ron", "--max-steps", "1", "--out"])
        .arg(&out_dir)
        .env("OMPI_COMM_WORLD_SIZE", "4")
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("built without MPI") && stderr.contains("--features mpi"), "{stderr}");
    assert!(!out_dir.exists());
}
