//! The schema's pattern of the JSON pointers a request may name
//! ([`coopsim_api::SCENARIO_POINTER_PATTERN`]) says what the server accepts: every field
//! of every preset scenario matches it, and what it refuses (issue 25 item 6: `"/"`, which
//! the schema admitted and the server refused) the sweep planner refuses too.

use coopsim_api::{GridAxis, SCENARIO_POINTER_PATTERN, SweepBase, SweepSpec};
use coopsim_sim::sweep::{Check, plan_sweep};
use serde_json::{Value, json};

/// Every pointer to a value of `doc` (objects' keys escaped as RFC 6901 says).
fn pointers(doc: &Value, at: String, out: &mut Vec<String>) {
    match doc {
        Value::Object(map) => {
            for (k, v) in map {
                let p = format!("{at}/{}", k.replace('~', "~0").replace('/', "~1"));
                out.push(p.clone());
                pointers(v, p, out);
            }
        }
        Value::Array(items) => {
            for (i, v) in items.iter().enumerate() {
                let p = format!("{at}/{i}");
                out.push(p.clone());
                pointers(v, p, out);
            }
        }
        _ => {}
    }
}

fn pattern() -> regex::Regex {
    regex::Regex::new(SCENARIO_POINTER_PATTERN).unwrap()
}

#[test]
fn every_field_of_every_preset_matches_the_pointer_pattern() {
    let re = pattern();
    let mut n = 0;
    for p in coopsim_sim::presets::presets() {
        let doc = serde_json::to_value(&p.scenario).unwrap();
        let mut all = Vec::new();
        pointers(&doc, String::new(), &mut all);
        for ptr in &all {
            assert!(re.is_match(ptr), "{}: {ptr} does not match", p.name);
            assert!(doc.pointer(ptr).is_some(), "{ptr}");
        }
        n += all.len();
    }
    assert!(n > 1000, "{n} pointers");
    // RFC 6901 escapes in a key (a URDF joint name may hold '/' or '~').
    for ok in ["/a~1b", "/a~0b", "/arms/0/model/locked_joints/j~01"] {
        assert!(re.is_match(ok), "{ok}");
    }
}

#[test]
fn what_the_pointer_pattern_refuses_the_sweep_planner_refuses() {
    let re = pattern();
    let base =
        serde_json::to_value(coopsim_sim::presets::preset("consistent").unwrap().scenario).unwrap();
    for bad in [
        "/",
        "",
        "sim/dt",
        "/sim/",
        "/sim//dt",
        "//sim",
        "/sim/dt~2",
        "/sim~",
    ] {
        assert!(!re.is_match(bad), "{bad:?} matches");
        let spec = SweepSpec {
            base: SweepBase {
                scenario: Some(base.clone()),
                preset: None,
                overrides: None,
            },
            grid: Some(vec![GridAxis {
                path: bad.into(),
                values: vec![json!(0.1)],
            }]),
            monte_carlo: None,
        };
        let e = match plan_sweep(&spec, 10, Check::Submission) {
            Ok(_) => panic!("{bad:?} accepted"),
            Err(e) => e,
        };
        assert_eq!(e.first().field, "/sweep/grid/0/path", "{bad:?}: {e}");
    }
}
