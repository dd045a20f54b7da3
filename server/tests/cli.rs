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
