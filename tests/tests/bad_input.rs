//! Bad input gets a clear error naming the field (JSON pointer) and the problem.

use coopsim_sim::{RunError, Simulation};
use coopsim_tests::*;
use serde_json::{Value, json};

fn base() -> Value {
    serde_json::to_value(preset("inconsistent_pd")).unwrap()
}

/// Compiles (without running) a scenario given as JSON; returns the first error.
fn first_error(v: &Value) -> coopsim_api::FieldError {
    let text = v.to_string();
    match coopsim_api::parse_scenario(&text).and_then(|s| Simulation::new(&s).map(|_| ())) {
        Ok(()) => panic!("expected an error for {text}"),
        Err(e) => e.first().clone(),
    }
}

fn with(pointer: &str, value: Value) -> Value {
    let mut v = base();
    *v.pointer_mut(pointer)
        .unwrap_or_else(|| panic!("no {pointer}")) = value;
    v
}

#[track_caller]
fn expect(v: Value, field: &str, phrase: &str) {
    let e = first_error(&v);
    assert_eq!(e.field, field, "wrong field for {phrase:?}: {e}");
    assert!(
        e.problem.contains(phrase),
        "problem {:?} should mention {phrase:?}",
        e.problem
    );
}

#[test]
fn wrong_lengths() {
    expect(
        with("/arms/0/q0", json!([0.0, 0.1, 0.2, 0.3, 0.4])),
        "/arms/0/q0",
        "6 values expected",
    );
    expect(
        with("/controller/kd", json!([1.0, 2.0, 3.0])),
        "/controller/kd",
        "n_1 + n_2 = 12 values",
    );
    expect(with("/arms", json!([])), "/arms", "length");
    expect(
        with("/controller/sigma", json!([1.0, 1.0])),
        "/controller/sigma",
        "length",
    );
}

#[test]
fn non_finite_numbers() {
    let mut s = preset("inconsistent_pd");
    s.object.mass = f64::NAN;
    let e = s.validate().unwrap_err();
    assert_eq!(e.first().field, "/object/mass");
    assert!(e.first().problem.contains("finite"));
    let mut s = preset("inconsistent_pd");
    s.arms[1].q0.as_mut().unwrap()[3] = f64::INFINITY;
    assert_eq!(s.validate().unwrap_err().first().field, "/arms/1/q0/3");
    // JSON itself cannot carry NaN; an overflowing literal is a parse error.
    let text = base().to_string().replace("\"mass\":3.0", "\"mass\":1e999");
    let e = coopsim_api::parse_scenario(&text).unwrap_err();
    assert!(e.first().problem.contains("number out of range"), "{e}");
}

#[test]
fn masses_and_inertias() {
    expect(with("/object/mass", json!(0.0)), "/object/mass", "> 0");
    expect(with("/object/mass", json!(-3.0)), "/object/mass", "> 0");
    expect(
        with(
            "/object/inertia",
            json!([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]),
        ),
        "/object/inertia",
        "positive definite",
    );
    expect(
        with(
            "/object/inertia",
            json!([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        ),
        "/object/inertia/1/0",
        "symmetric",
    );
    expect(
        with("/controller/gravity_compensation/object_mass", json!(-1.0)),
        "/controller/gravity_compensation/object_mass",
        ">= 0",
    );
    let mut scale = vec![1.0; 12];
    scale[3] = -0.5;
    expect(
        with(
            "/controller/gravity_compensation/link_mass_scale",
            json!(scale),
        ),
        "/controller/gravity_compensation/link_mass_scale/3",
        ">= 0",
    );
    expect(
        with("/arms/0/friction", json!([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])),
        "/arms/0/friction/2",
        ">= 0",
    );
}

#[test]
fn quaternions() {
    expect(
        with(
            "/setpoint/q_ad",
            json!({"w": 0.0, "x": 0.0, "y": 0.0, "z": 0.0}),
        ),
        "/setpoint/q_ad",
        "zero quaternion",
    );
    expect(
        with(
            "/arms/1/base/orientation",
            json!({"w": 2.0, "x": 0.0, "y": 0.0, "z": 0.0}),
        ),
        "/arms/1/base/orientation",
        "not a unit quaternion",
    );
    expect(
        with("/setpoint/q_rd", json!([1.0, 0.0, 0.0, 0.0])),
        "/setpoint/q_rd",
        "not an array",
    );
    // Near-unit quaternions are normalised: the run equals the one with the exact value.
    let q = base()["setpoint"]["q_ad"].clone();
    let scaled = json!({"w": q["w"].as_f64().unwrap() * (1.0 + 5e-7), "x": q["x"].as_f64().unwrap() * (1.0 + 5e-7),
        "y": q["y"].as_f64().unwrap() * (1.0 + 5e-7), "z": q["z"].as_f64().unwrap() * (1.0 + 5e-7)});
    let mut short = with("/setpoint/q_ad", scaled);
    short["sim"]["duration"] = json!(0.05);
    let mut exact = base();
    exact["sim"]["duration"] = json!(0.05);
    let a = coopsim_sim::run_json(&short.to_string(), &mut coopsim_sim::NoObserver).unwrap();
    let b = coopsim_sim::run_json(&exact.to_string(), &mut coopsim_sim::NoObserver).unwrap();
    assert_close(
        "normalised q_ad",
        &a.summary.final_state.q,
        &b.summary.final_state.q,
        1e-15,
        0.0,
    );
}

#[test]
fn time_settings() {
    expect(with("/sim/dt", json!(0.0)), "/sim/dt", "must lie in");
    expect(with("/sim/dt", json!(0.5)), "/sim/dt", "must lie in");
    expect(
        with("/sim/duration", json!(-1.0)),
        "/sim/duration",
        "must lie in",
    );
    expect(
        with("/sim/duration", json!(1e6)),
        "/sim/duration",
        "must lie in",
    );
    expect(
        with("/sim/duration", json!(1.0005)),
        "/sim/duration",
        "multiple of dt",
    );
    expect(
        with("/sim/record_dt", json!(0.0001)),
        "/sim/record_dt",
        "[dt, duration]",
    );
    expect(
        with("/sim/record_dt", json!(0.0015)),
        "/sim/record_dt",
        "multiple of dt",
    );
    expect(
        with("/sim/integrator", json!("euler")),
        "/sim/integrator",
        "unknown variant",
    );
    let mut v = base();
    v["sim"]["stabilization"] = json!({"baumgarte_rate": 1000.0});
    expect(v, "/sim/stabilization/baumgarte_rate", "unstable");
    let mut v = base();
    v["sim"]["dt"] = json!(1e-6);
    v["sim"]["duration"] = json!(3000.0);
    expect(v, "/sim/duration", "exceeds the limit");
}

#[test]
fn controller_settings() {
    expect(
        with("/controller/sigma/0", json!(1.5)),
        "/controller/sigma/0",
        "[0, 1]",
    );
    expect(
        with("/controller/sigma/5", json!(-0.1)),
        "/controller/sigma/5",
        "[0, 1]",
    );
    expect(
        with("/controller/kp_pos/1", json!(0.0)),
        "/controller/kp_pos/1",
        "> 0",
    );
    expect(
        with("/controller/kp_ori", json!(-40.0)),
        "/controller/kp_ori",
        "> 0",
    );
    expect(
        with("/controller/law", json!("pid")),
        "/controller/law",
        "unknown variant",
    );
    expect(
        with(
            "/controller/force_feedback",
            json!({"kf": [1, 1, 1, 1, 1, -1], "h_int_d": [0, 0, 0, 0, 0, 0], "mode": "algebraic"}),
        ),
        "/controller/force_feedback/kf/5",
        ">= 0",
    );
    expect(
        with(
            "/controller/force_feedback",
            json!({"kf": [1, 1, 1, 1, 1, 1], "h_int_d": [0, 0, 0, 0, 0, 0], "mode": "instant"}),
        ),
        "/controller/force_feedback/mode",
        "unknown variant",
    );
}

#[test]
fn structure_and_names() {
    let mut v = base();
    v["colour"] = json!("blue");
    let e = first_error(&v);
    assert!(e.problem.contains("unknown field `colour`"), "{e}");
    let mut v = base();
    v.as_object_mut().unwrap().remove("sim");
    assert!(first_error(&v).problem.contains("missing field `sim`"));
    expect(
        with("/arms/0/model", json!("kuka_lwr")),
        "/arms/0/model",
        "unknown built-in robot",
    );
    let mut robot: Value = serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).unwrap();
    robot["joints"].as_array_mut().unwrap().pop();
    robot["links"].as_array_mut().unwrap().pop();
    expect(
        with("/arms/0/model", robot),
        "/arms/0/model/joints",
        "at least 6 joints",
    );
    let mut robot: Value = serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).unwrap();
    robot["joints"][2]["type"] = json!("spherical");
    expect(
        with("/arms/1/model", robot),
        "/arms/1/model/joints/2/type",
        "revolute",
    );
    let mut robot: Value = serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).unwrap();
    robot
        .as_object_mut()
        .unwrap()
        .remove("torque_limits_reference");
    let mut v = with("/arms/0/model", robot);
    v["controller"]["torque_saturation"] = json!(true);
    expect(v, "/controller/torque_saturation", "no torque limits");
}

#[test]
fn geometry_at_the_start() {
    // q0 that does not close the chain: the residual is reported.
    let mut v = base();
    v["arms"][1]["q0"][1] = json!(v["arms"][1]["q0"][1].as_f64().unwrap() + 0.01);
    let e = first_error(&v);
    assert_eq!(e.field, "/arms/1/q0");
    assert!(
        e.problem.contains("violates the grasp") && e.problem.contains(" m and "),
        "{e}"
    );
    // A consistent position with inconsistent velocities.
    expect(
        with("/arms/1/qd0", json!([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])),
        "/arms/1/qd0",
        "initial velocities violate the grasp",
    );
    // Wrist singularity of arm 1 (q5 = 0).
    expect(
        with("/arms/0/q0/4", json!(0.0)),
        "/arms/0/q0",
        "singular at the start",
    );
    // Tool frames rotated by pi relative to each other: absolute orientation undefined.
    expect(
        with(
            "/object/grasps/1/orientation",
            json!({"w": 0.0, "x": 0.0, "y": 0.0, "z": 1.0}),
        ),
        "/object/grasps",
        "absolute orientation",
    );
}

#[test]
fn run_json_distinguishes_bad_input_from_failed_runs() {
    let err = coopsim_sim::run_json("{not json", &mut coopsim_sim::NoObserver).unwrap_err();
    assert!(matches!(err, RunError::Invalid(_)));
    assert!(err.to_string().contains("invalid JSON"));
    let mut v = base();
    v["sim"]["duration"] = json!(0.1);
    let err = coopsim_sim::run_json(&v.to_string(), &mut |t: f64, _d: f64| t < 0.05)
        .expect_err("cancelled");
    assert!(
        matches!(
            err,
            RunError::Simulation(coopsim_sim::sim::closed_loop::SimError::Cancelled { .. })
        ),
        "{err}"
    );
}

#[test]
fn an_inline_robot_equal_to_the_built_in_one_gives_the_same_run() {
    let robot: Value = serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).unwrap();
    let mut inline = with("/arms/0/model", robot.clone());
    inline["arms"][1]["model"] = robot;
    inline["sim"]["duration"] = json!(0.2);
    let mut builtin = base();
    builtin["sim"]["duration"] = json!(0.2);
    let a = coopsim_sim::run_json(&inline.to_string(), &mut coopsim_sim::NoObserver).unwrap();
    let b = coopsim_sim::run_json(&builtin.to_string(), &mut coopsim_sim::NoObserver).unwrap();
    assert_eq!(a.series, b.series);
    // Link 3 of the PUMA violates the triangle inequality: a warning, not a rejection.
    assert!(
        a.warnings.iter().any(|w| w.contains("triangle inequality")),
        "{:?}",
        a.warnings
    );
    assert!(!b.warnings.iter().any(|w| w.contains("triangle inequality")));
}

/// Regression (hardening issue, item 12): a typo in an inline robot was ignored.
#[test]
fn a_typo_in_an_inline_robot_is_refused() {
    for (path, key) in [
        ("", "masss"),
        ("/links/2", "masss"),
        ("/joints/0", "alpah"),
        ("/torque_limits_reference", "valuse"),
    ] {
        let mut robot: Value =
            serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).unwrap();
        robot.pointer_mut(path).unwrap()[key] = json!(2.0);
        let e = first_error(&with("/arms/0/model", robot));
        assert!(
            e.problem.contains(&format!("unknown field `{key}`")),
            "{path}/{key}: {e}"
        );
    }
}

/// Regression (hardening issue, item 11): a massless distal link passed validation and
/// failed at run time as "both arms lost rank"; now the start names the link.
#[test]
fn a_massless_distal_dh_link_is_named_at_the_start() {
    let mut robot: Value = serde_json::from_str(coopsim_sim::model::builtin::PUMA560_JSON).unwrap();
    robot["links"][5]["mass"] = json!(0.0);
    robot["links"][5]["inertia_about_com"] =
        json!([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]);
    expect(
        with("/arms/1/model", robot),
        "/arms/1/model",
        "joint \"joint6\" moves no mass or no inertia about its axis (link 6",
    );
}

/// Regression (hardening issue, item 16): the start's singularity test mixed metres and
/// radians; the measure is now the same whatever the unit of length.
#[test]
fn the_singularity_measure_does_not_depend_on_the_unit_of_length() {
    use coopsim_sim::dynamics::arm::{ArmKinematics, forward_kinematics};
    use coopsim_sim::dynamics::spatial::*;
    use coopsim_sim::model::{builtin, dh, ik};
    let spec = builtin::puma560_spec();
    let mut scaled = spec.clone();
    for j in &mut scaled.joints {
        j.a *= 1000.0;
        j.d *= 1000.0;
    }
    let q = jvec(&[0.3, 0.5, -2.9, 0.3, 1.1, -0.2]);
    let tool = |s: f64| Frame::new(Mat3::identity(), Vec3::new(0.0, 0.0, 0.18 * s));
    let measure = |spec: &coopsim_api::RobotSpec, s: f64| {
        let m = dh::from_robot(spec, Frame::IDENTITY, tool(s), "").unwrap();
        let mut kin = ArmKinematics::default();
        forward_kinematics(&m, &q, &mut kin);
        ik::singularity_measure(&m, &kin)
    };
    let (a, b) = (measure(&spec, 1.0), measure(&scaled, 1000.0));
    assert!(a > 1e-3, "{a}");
    assert!((a - b).abs() < 1e-12 * a.max(1.0), "{a} vs {b}");
}
