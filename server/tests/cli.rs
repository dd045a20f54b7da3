//! The `coopsim` binary end to end: reference fixtures reproduced, presets, bad input.

use std::process::Command;

fn coopsim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_coopsim"))
}

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures")
        .join(name)
}

/// The agreement bound for internal forces [N, N m].
const H_INT_TOL: f64 = 1e-6;

#[test]
fn run_reproduces_a_reference_fixture_and_writes_out() {
    let out = std::env::temp_dir().join(format!("coopsim-cli-{}.json", std::process::id()));
    let status = coopsim()
        .args(["run"])
        .arg(fixture("dev3_inconsistent_filtered.json"))
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    std::fs::remove_file(&out).ok();
    let fx: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture("dev3_inconsistent_filtered.json")).unwrap(),
    )
    .unwrap();
    let got = result["summary"]["final"]["h_int"].as_array().unwrap();
    let want = fx["expected"]["final"]["h_int"].as_array().unwrap();
    assert_eq!((got.len(), want.len()), (6, 6), "h_int has 6 entries");
    for (g, w) in got.iter().zip(want) {
        assert!((g.as_f64().unwrap() - w.as_f64().unwrap()).abs() < H_INT_TOL);
    }
    assert_eq!(result["series"].as_array().unwrap().len(), 801);
    assert_eq!(result["format"], "coopsim-result-v1");
}

#[test]
fn presets_are_listed_printed_and_runnable() {
    let list = coopsim().arg("presets").output().unwrap();
    assert!(list.status.success());
    let text = String::from_utf8(list.stdout).unwrap();
    for name in [
        "consistent",
        "inconsistent_pd",
        "force_feedback_sampled_unstable",
        "general_grasp",
        "unstable_equilibrium",
    ] {
        assert!(text.contains(name), "{name} missing from the list");
    }
    let shown = coopsim()
        .args(["presets", "partial_sigma"])
        .output()
        .unwrap();
    let scenario: coopsim_api::Scenario = serde_json::from_slice(&shown.stdout).unwrap();
    assert_eq!(scenario.controller.sigma, [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
    let run = coopsim()
        .args(["run", "--preset", "consistent", "--summary-only"])
        .output()
        .unwrap();
    assert!(run.status.success());
    let r: coopsim_api::SimResult = serde_json::from_slice(&run.stdout).unwrap();
    assert!(r.series.is_empty());
    assert!(r.summary.final_state.h_int.iter().all(|v| v.abs() < 1e-6));
}

#[test]
fn bad_input_exits_2_with_a_field_specific_message() {
    let path = std::env::temp_dir().join(format!("coopsim-bad-{}.json", std::process::id()));
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture("dev1_consistent_pd.json")).unwrap())
            .unwrap();
    v["scenario"]["controller"]["sigma"][2] = serde_json::json!(2.0);
    std::fs::write(&path, v.to_string()).unwrap();
    let out = coopsim().arg("run").arg(&path).output().unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("/controller/sigma/2") && err.contains("[0, 1]"),
        "{err}"
    );
    let out = coopsim()
        .args(["run", "--preset", "nope"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("unknown preset")
    );
    let out = coopsim()
        .args(["run", "/no/such/file.json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("cannot read")
    );
}

/// A scenario file naming its URDF files (relative to the scenario's folder) gives the
/// same result as the same chains given inline; a missing file is a clear error.
#[test]
fn urdf_files_are_read_relative_to_the_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let robots =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../wasm-sim/src/model/robots");
    std::fs::create_dir(dir.path().join("urdf")).unwrap();
    std::fs::copy(
        robots.join("panda.urdf"),
        dir.path().join("urdf/panda.urdf"),
    )
    .unwrap();
    std::fs::copy(
        robots.join("ur5_robot.urdf"),
        dir.path().join("urdf/ur5.urdf"),
    )
    .unwrap();
    let fx: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture("dev6_panda_ur5_inconsistent.json")).unwrap(),
    )
    .unwrap();
    let mut v = fx["scenario"].clone();
    v["sim"]["duration"] = serde_json::json!(0.5);
    let inline = dir.path().join("inline.json");
    std::fs::write(&inline, v.to_string()).unwrap();
    for (i, file) in ["urdf/panda.urdf", "urdf/ur5.urdf"].iter().enumerate() {
        let m = v["arms"][i]["model"].as_object_mut().unwrap();
        m.remove("urdf");
        m.insert("urdf_file".into(), serde_json::json!(file));
    }
    let by_file = dir.path().join("by_file.json");
    std::fs::write(&by_file, v.to_string()).unwrap();
    let run = |p: &std::path::Path| {
        let out = coopsim()
            .arg("run")
            .arg(p)
            .arg("--summary-only")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mut r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        r["summary"]["wall_time_s"] = serde_json::json!(0);
        r
    };
    let (a, b) = (run(&inline), run(&by_file));
    assert_eq!(a, b);
    assert_eq!(a["arms"][0]["n"], 7);
    assert_eq!(a["arms"][1]["joint_names"][5], "wrist_3_joint");
    // Run from another working directory: the path is relative to the scenario file.
    let out = coopsim()
        .current_dir(std::env::temp_dir())
        .arg("run")
        .arg(&by_file)
        .arg("--summary-only")
        .output()
        .unwrap();
    assert!(out.status.success());
    v["arms"][1]["model"]["urdf_file"] = serde_json::json!("urdf/nope.urdf");
    std::fs::write(&by_file, v.to_string()).unwrap();
    let out = coopsim().arg("run").arg(&by_file).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("/arms/1/model/urdf_file") && err.contains("nope.urdf"),
        "{err}"
    );
}

#[test]
fn urdf_command_shows_the_tree_and_the_chain() {
    let robots =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../wasm-sim/src/model/robots");
    let out = coopsim()
        .arg("urdf")
        .arg(robots.join("ur5_robot.urdf"))
        .args(["--tip", "tool0"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("arm: 6 joints"), "{text}");
    assert!(
        text.contains("wrist_3_joint") && text.contains("tool0"),
        "{text}"
    );
    let out = coopsim()
        .arg("urdf")
        .arg(robots.join("ur5_robot.urdf"))
        .args(["--tip", "tool00"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8(out.stderr).unwrap().contains("\"tool0\""));
}

/// `coopsim sweep` runs a Monte Carlo sweep here: in SIMD batches on two threads its
/// table equals, number for number, the table of every run alone on one thread; bad
/// options and bad sweeps exit 2 naming the problem.
#[test]
fn sweep_runs_in_batches_and_equals_every_run_alone() {
    let dir = std::env::temp_dir().join(format!("coopsim-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let sweep = serde_json::json!({"sweep": {
        "base": {"preset": "inconsistent_pd", "overrides": {"/sim/duration": 0.2}},
        "monte_carlo": {"samples": 9, "seed": 5, "perturbations": [
            {"path": "/controller/kp_pos/0", "mode": "scale", "distribution": "uniform", "low": 0.8, "high": 1.2},
            {"path": "/setpoint/p_ad/2", "mode": "add", "distribution": "normal", "mean": 0.0, "std": 0.01}
        ]}
    }});
    let file = dir.join("sweep.json");
    std::fs::write(&file, sweep.to_string()).unwrap();
    let table = |args: &[&str], name: &str| {
        let out = dir.join(name);
        let status = coopsim()
            .arg("sweep")
            .arg(&file)
            .args(args)
            .arg("-o")
            .arg(&out)
            .status()
            .unwrap();
        assert!(status.success(), "{args:?}");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        v.as_object_mut().unwrap().remove("wall_time_s");
        v
    };
    let alone = table(&["--lanes", "1", "--threads", "1"], "alone.json");
    let batched = table(&["--lanes", "4", "--threads", "2"], "batched.json");
    assert_eq!(alone["format"], "coopsim-sweep-v1");
    assert_eq!(alone["runs"], 9);
    assert_eq!(alone["succeeded"], 9, "{alone}");
    assert_eq!(alone, batched);
    let out = coopsim()
        .arg("sweep")
        .arg(&file)
        .args(["--lanes", "3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8(out.stderr)
            .unwrap()
            .contains("--lanes must be 1, 2, 4 or 8")
    );
    let mut bad = sweep.clone();
    bad["sweep"]["monte_carlo"]["samples"] = serde_json::json!(0);
    std::fs::write(&file, bad.to_string()).unwrap();
    let out = coopsim().arg("sweep").arg(&file).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("/sweep/monte_carlo/samples"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
