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

use coopsim_api::Scenario;
use coopsim_tests::*;
use serde_json::{Value, json};

const GOLDEN: &str = "dh_golden.json";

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
    for (name, s) in scenarios {
        let g = &runs[&name];
        let r = record(&s);
        assert_eq!(
            project(&r["summary"], &g["summary"]),
            g["summary"],
            "{name}: summary changed"
        );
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
        assert_eq!(
            fnv1a(&serde_json::to_string(&series).unwrap()),
            g["series_fnv1a"].as_str().unwrap(),
            "{name}: series changed"
        );
    }
}
