//! The DH path (built-in `puma560` and inline DH robots) must give the same results to
//! the last digit as before the arms became general serial chains (issue "Arms from
//! URDF"). `fixtures/dh_golden.json` holds, for every preset, the four reference runs and
//! a few variants that exercise the other integrators, projection, friction, saturation
//! and an inline robot, the results of the 6-joint-only implementation (commit abc258a):
//! the summary as JSON and an FNV-1a digest of the series' JSON text. Every number of the
//! new implementation must print the same shortest round-trip decimal, so equal text
//! means equal bits.
//!
//! Regenerate (only when a change of the numbers is intended and explained):
//! `COOPSIM_BLESS=1 cargo test -p coopsim-tests --test dh_regression`.
//!
//! # Since issue 11: bit-identical, or within a stated round-off bound
//! Changes of the hot path that reorder floating-point operations (issue 11) change the
//! results in the last bits. A run passes if its series still hashes to the golden digest
//! (bit-identical), or else if every number of its summary and of the golden sampled series
//! (`dh_golden_series.json`: every [`SERIES_STRIDE`]-th sample and the last, written from a
//! build whose series hashed to the golden digests, so they are the golden runs' own
//! numbers) is within [`DH_ROUNDOFF_TOLERANCE`] ([`DH_UNSTABLE_LOOP_TOLERANCE`] for the
//! one run whose force loop diverges by design). Sample counts and warnings stay exact, and
//! so do strings, booleans and integers in the summary.
//! Write the sampled series (only from a build that still matches the digests; checked):
//! `COOPSIM_BLESS_SERIES=1 cargo test -p coopsim-tests --test dh_regression`.

use coopsim_api::Scenario;
use coopsim_tests::*;
use serde_json::{Value, json};

const GOLDEN: &str = "dh_golden.json";
/// The golden runs' sampled series, as numbers (see the module documentation).
const GOLDEN_SERIES: &str = "dh_golden_series.json";
/// Every this many samples of a golden run (and its last) are kept in [`GOLDEN_SERIES`].
const SERIES_STRIDE: usize = 100;

/// Bound on `|new - golden| / max(|golden|, 1)` (SI units: m, rad, N, N m, J, s) for
/// every number of a DH run that is not bit-identical to its golden run.
///
/// What changes the bits (issue 11): the CRBA in Plücker form (`M(q)` summed in another
/// order), the KKT factor from `U_i = L_i^-1 J_i^T` (`J M^-1 J^T = U^T U`, `qdd` by
/// forward and back substitution) and the DH forward kinematics (each joint as two column
/// rotations, world inertias `R I R^T` by their six entries) and the control law's one
/// `J^T` product for `J^T (filtered K_p e + W^+ g_o)`. Each evaluation then differs
/// by round-off, about 1e-16 relative.
/// Why that stays bounded: every golden run but [`UNSTABLE_LOOP_RUN`] is a regulated
/// closed loop, exponentially stable about its equilibrium (the Lyapunov function
/// (44)-(46) decreases, SPEC §7), so a perturbation of the accelerations is damped rather
/// than amplified and the differences stay at round-off times a modest factor (the escape
/// from {-1, 0} in `unstable_equilibrium` starts a finite distance from that equilibrium,
/// not from round-off, and then converges like the others). Measured: at most 4.0e-13
/// after the CRBA change (the saturated inline DH robot; the presets 0.6-1.8e-13), 6.0e-13
/// after the KKT change too, 1.1e-12 after the FK change too (both Heun with projection,
/// whose Newton projection stops at a drift of 1e-14), 3.8e-13 after the control-law
/// change too (`unstable_equilibrium`), 5.1e-13 after the joint angles' sine and cosine
/// became our own (`dynamics/trig.rs`, within 1 ulp of glibc; `unstable_equilibrium`
/// again), 5.9e-13 after the Cholesky pivots' `sqrt(d) (1/d)` (Heun with projection; the
/// same with the third round of the angles' reduction), 4.3e-13 after the 6 x 6 Schur
/// complement with arm 1 carrying the object (Heun with projection); the bound is 100 times the first,
/// for other platforms' libm and later reorderings of the same kind.
const DH_ROUNDOFF_TOLERANCE: f64 = 4e-11;

/// The golden run whose sampled internal-force loop is unstable by design (K_f = 1.01,
/// per-period multiplier -1.01).
const UNSTABLE_LOOP_RUN: &str = "preset force_feedback_sampled_unstable";

/// [`DH_ROUNDOFF_TOLERANCE`] for [`UNSTABLE_LOOP_RUN`]. Its internal wrench grows by 1.01
/// per control period to about 2.5e5 N, and its joint torques to 1e5 N m, while the net
/// torques that move the arms stay of order 10 N m (under a rigid grasp the internal
/// wrench does not move the system, SPEC §7): the motion is the small difference of large
/// torques, so its round-off is about |tau| / |net| ~ 1e4 times that of the regulated runs
/// (which it still is, the motion being regulated). Measured: 1.6e-9 after the CRBA
/// change, 4.1e-9 after the KKT change too, 1.6e-9 after the FK change too, 1.5e-9 after
/// the control-law change too, 3.6e-9 after the 6 x 6 Schur complement; the bound is 100
/// times the first.
const DH_UNSTABLE_LOOP_TOLERANCE: f64 = 2e-7;

/// FNV-1a, 64 bit: a digest of text (not cryptographic; it only has to notice a change).
fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Keeps only the keys of `v` that `shape` has (recursively): fields added to the result
/// format later do not count as changes.
fn project(v: &Value, shape: &Value) -> Value {
    match (v, shape) {
        (Value::Object(m), Value::Object(s)) => Value::Object(
            s.iter()
                .map(|(k, sv)| (k.clone(), m.get(k).map_or(Value::Null, |x| project(x, sv))))
                .collect(),
        ),
        (Value::Array(a), Value::Array(s)) if !s.is_empty() => {
            Value::Array(a.iter().map(|x| project(x, &s[0])).collect())
        }
        _ => v.clone(),
    }
}

fn scenarios() -> Vec<(String, Scenario)> {
    let mut out: Vec<(String, Scenario)> = coopsim_sim::presets::presets()
        .into_iter()
        .filter(|p| {
            p.scenario.arms.iter().all(
                |a| matches!(&a.model, coopsim_api::ArmModelSpec::Builtin(n) if n == "puma560"),
            )
        })
        .map(|p| (format!("preset {}", p.name), p.scenario))
        .collect();
    for name in [
        "dev1_consistent_pd",
        "dev2_inconsistent_pd",
        "dev3_inconsistent_filtered",
        "dev4_force_feedback",
    ] {
        let s = coopsim_api::scenario_from_value(fixture_json(&format!("{name}.json"))).unwrap();
        out.push((name.to_string(), s));
    }
    let base = preset("inconsistent_pd");
    let mut v = serde_json::to_value(&base).unwrap();
    v["sim"]["integrator"] = json!("heun");
    v["sim"]["duration"] = json!(2.0);
    v["sim"]["stabilization"] = json!({"baumgarte_rate": 10.0, "projection": true});
    out.push((
        "heun with projection".into(),
        serde_json::from_value(v).unwrap(),
    ));
    let mut v = serde_json::to_value(&base).unwrap();
    v["sim"]["integrator"] = json!("semi_implicit_euler");
    v["sim"]["duration"] = json!(1.0);
    v["sim"]["dt"] = json!(0.0005);
    v["arms"][0]["friction"] = json!([0.5, 0.4, 0.3, 0.02, 0.02, 0.01]);
    out.push((
        "euler with friction".into(),
        serde_json::from_value(v).unwrap(),
    ));
    // An inline DH robot: the PUMA with heavier links and a torque saturation.
    let mut robot: Value = serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).unwrap();
    for link in robot["links"].as_array_mut().unwrap() {
        let m = link["mass"].as_f64().unwrap();
        link["mass"] = json!(m * 1.25);
    }
    let mut v = serde_json::to_value(preset("general_grasp")).unwrap();
    v["arms"][1]["model"] = robot;
    v["controller"]["torque_saturation"] = json!(true);
    v["controller"]["kp_pos"] = json!([4000.0, 4000.0, 4000.0]);
    v["sim"]["duration"] = json!(2.0);
    out.push((
        "inline DH robot, saturated".into(),
        serde_json::from_value(v).unwrap(),
    ));
    out
}

/// Every [`SERIES_STRIDE`]-th sample of a series, and its last.
fn sampled(series: &Value) -> Value {
    let a = series.as_array().unwrap();
    Value::Array(
        a.iter()
            .enumerate()
            .filter(|(k, _)| k % SERIES_STRIDE == 0 || *k + 1 == a.len())
            .map(|(_, v)| v.clone())
            .collect(),
    )
}

/// Checks `new` against `golden` (same shape; strings, booleans and integers exact, other
/// numbers within `tolerance`); returns the largest normalised difference.
fn compare(what: &str, new: &Value, golden: &Value, tolerance: f64) -> f64 {
    match (new, golden) {
        (Value::Number(a), Value::Number(b)) if b.is_f64() || a.is_f64() => {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            let d = (a - b).abs() / b.abs().max(1.0);
            assert!(
                d <= tolerance,
                "{what}: {a:e} against the golden {b:e} (normalised difference {d:e} > {tolerance:e})"
            );
            d
        }
        (Value::Array(a), Value::Array(b)) => {
            assert_eq!(a.len(), b.len(), "{what}: length");
            a.iter()
                .zip(b)
                .enumerate()
                .map(|(k, (x, y))| compare(&format!("{what}[{k}]"), x, y, tolerance))
                .fold(0.0, f64::max)
        }
        (Value::Object(a), Value::Object(b)) => {
            assert_eq!(a.len(), b.len(), "{what}: keys");
            b.iter()
                .map(|(k, y)| compare(&format!("{what}/{k}"), &a[k], y, tolerance))
                .fold(0.0, f64::max)
        }
        _ => {
            assert_eq!(new, golden, "{what}");
            0.0
        }
    }
}

fn record(s: &Scenario) -> Value {
    let mut r = serde_json::to_value(run(s)).unwrap();
    r["summary"]["wall_time_s"] = json!(0.0);
    let series = r["series"].take();
    json!({"summary": r["summary"], "warnings": r["warnings"], "series": series})
}

#[test]
fn dh_results_are_unchanged_to_the_last_digit() {
    if std::env::var_os("COOPSIM_BLESS").is_some() {
        let golden: serde_json::Map<String, Value> = scenarios()
            .into_iter()
            .map(|(name, s)| {
                let r = record(&s);
                let shape = r["series"][0].clone();
                let digest = fnv1a(&serde_json::to_string(&r["series"]).unwrap());
                let entry = json!({
                    "summary": r["summary"], "warnings": r["warnings"],
                    "samples": r["series"].as_array().unwrap().len(),
                    "sample_shape": shape, "series_fnv1a": digest,
                });
                (name, entry)
            })
            .collect();
        let text = serde_json::to_string_pretty(&json!({
            "source": "results of the 6-joint-only implementation (commit abc258a), see tests/tests/dh_regression.rs",
            "runs": golden,
        }))
        .unwrap();
        std::fs::write(fixture_path(GOLDEN), text + "\n").unwrap();
        return;
    }
    let golden = fixture_json(GOLDEN);
    let runs = golden["runs"].as_object().unwrap();
    let scenarios = scenarios();
    assert_eq!(runs.len(), scenarios.len(), "golden runs");
    if std::env::var_os("COOPSIM_BLESS_SERIES").is_some() {
        let sampled_runs: serde_json::Map<String, Value> = scenarios
            .iter()
            .map(|(name, s)| {
                let g = &runs[name];
                let r = record(s);
                let series = project(&r["series"], &Value::Array(vec![g["sample_shape"].clone()]));
                assert_eq!(
                    fnv1a(&serde_json::to_string(&series).unwrap()),
                    g["series_fnv1a"].as_str().unwrap(),
                    "{name}: the sampled series must come from a build that matches the golden digests"
                );
                (name.clone(), sampled(&series))
            })
            .collect();
        let text = serde_json::to_string(&json!({
            "source": format!("every {SERIES_STRIDE}th sample and the last of the runs of {GOLDEN}, from a build whose series hashed to its digests; see tests/tests/dh_regression.rs"),
            "stride": SERIES_STRIDE,
            "runs": sampled_runs,
        }))
        .unwrap();
        std::fs::write(fixture_path(GOLDEN_SERIES), text + "\n").unwrap();
        return;
    }
    let golden_series = fixture_json(GOLDEN_SERIES);
    assert_eq!(golden_series["stride"].as_u64(), Some(SERIES_STRIDE as u64));
    let mut identical = Vec::new();
    let mut differences = Vec::new();
    for (name, s) in scenarios {
        let g = &runs[&name];
        let r = record(&s);
        let summary = project(&r["summary"], &g["summary"]);
        // Joint-range warnings are new (limits are now reported): the rest are unchanged.
        let warnings: Vec<&Value> = r["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|w| !w.as_str().unwrap().contains(" left its range "))
            .collect();
        let golden_warnings: Vec<&Value> = g["warnings"].as_array().unwrap().iter().collect();
        assert_eq!(warnings, golden_warnings, "{name}: warnings changed");
        let series = project(&r["series"], &Value::Array(vec![g["sample_shape"].clone()]));
        assert_eq!(
            series.as_array().unwrap().len() as u64,
            g["samples"].as_u64().unwrap(),
            "{name}: sample count"
        );
        if fnv1a(&serde_json::to_string(&series).unwrap()) == g["series_fnv1a"].as_str().unwrap() {
            assert_eq!(summary, g["summary"], "{name}: summary changed");
            identical.push(name);
            continue;
        }
        let tolerance = if name == UNSTABLE_LOOP_RUN {
            DH_UNSTABLE_LOOP_TOLERANCE
        } else {
            DH_ROUNDOFF_TOLERANCE
        };
        let d = compare(
            &format!("{name}: summary"),
            &summary,
            &g["summary"],
            tolerance,
        )
        .max(compare(
            &format!("{name}: series"),
            &sampled(&series),
            &golden_series["runs"][&name],
            tolerance,
        ));
        differences.push(format!("{name}: {d:.1e} (bound {tolerance:.0e})"));
    }
    println!(
        "bit-identical to the golden runs: {identical:?}; largest normalised differences of the others: {differences:?}"
    );
}
