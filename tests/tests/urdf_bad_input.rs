//! URDF arms given wrongly: every mistake gets an error naming the field (a JSON pointer
//! into the scenario) and saying what is wrong, with the line of the document where one
//! applies; physically odd but legal inputs get warnings with the numbers.

use coopsim_sim::Simulation;
use coopsim_sim::model::builtin::PANDA_URDF;
use coopsim_tests::*;
use serde_json::{Value, json};

/// The two-Panda preset with arm 1 given as a URDF document.
fn with_urdf(urdf: &str, chain: Value) -> Value {
    let mut v = serde_json::to_value(preset("panda_pair")).unwrap();
    let mut model = json!({"urdf": urdf});
    for (k, x) in chain.as_object().unwrap() {
        model[k] = x.clone();
    }
    v["arms"][0]["model"] = model;
    v
}

fn panda_chain() -> Value {
    json!({
        "base_link": "panda_link0", "tip_link": "panda_hand",
        "locked_joints": {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}
    })
}

fn first_error(v: &Value) -> coopsim_api::FieldError {
    let text = v.to_string();
    match coopsim_api::parse_scenario(&text).and_then(|s| Simulation::new(&s).map(|_| ())) {
        Ok(()) => panic!("expected an error"),
        Err(e) => e.first().clone(),
    }
}

#[track_caller]
fn expect(v: &Value, field: &str, phrases: &[&str]) {
    let e = first_error(v);
    assert_eq!(e.field, field, "wrong field: {e}");
    for p in phrases {
        assert!(
            e.problem.contains(p),
            "{:?} should mention {p:?}",
            e.problem
        );
    }
}

#[test]
fn the_panda_urdf_given_inline_equals_the_builtin() {
    // The inline document with the built-in's chain compiles and runs like "panda".
    let inline = with_urdf(PANDA_URDF, panda_chain());
    let s: coopsim_api::Scenario = serde_json::from_value(inline).unwrap();
    let mut short = s.clone();
    short.sim.duration = 0.2;
    let mut builtin = preset("panda_pair");
    builtin.sim.duration = 0.2;
    let (a, b) = (run(&short), run(&builtin));
    assert_eq!(a.summary.final_state, b.summary.final_state);
    assert_eq!(a.arms[0].model, "panda");
    assert_eq!(b.arms[0].model, "panda");
    assert_eq!(a.arms[0].n, 7);
    assert_eq!(a.arms[0].joint_names[6], "panda_joint7");
}

#[test]
fn malformed_xml_names_line_and_column() {
    // Drop the closing tag of the first link: the error points at the document.
    let broken = PANDA_URDF.replacen("</link>", "", 1);
    expect(
        &with_urdf(&broken, panda_chain()),
        "/arms/0/model/urdf",
        &["not well-formed XML at line 351, column 1"],
    );
    expect(
        &with_urdf("<robot name='x'><link name='a'>", panda_chain()),
        "/arms/0/model/urdf",
        &["not well-formed"],
    );
    let bad_number = PANDA_URDF.replacen("<mass value=\"0.73\"/>", "<mass value=\"0.7.3\"/>", 1);
    assert_ne!(bad_number, PANDA_URDF);
    expect(
        &with_urdf(&bad_number, panda_chain()),
        "/arms/0/model/urdf",
        &[
            "<mass> of link \"panda_hand\" (line 236, column 13)",
            "value=\"0.7.3\" is not a finite number",
        ],
    );
    let short_axis = PANDA_URDF.replacen("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0\"/>", 1);
    expect(
        &with_urdf(&short_axis, panda_chain()),
        "/arms/0/model/urdf",
        &[
            "<axis> of joint \"panda_joint1\"",
            "must have 3 numbers",
            "line 45",
        ],
    );
}

#[test]
fn entity_declarations_are_refused_without_expansion() {
    let i = PANDA_URDF.find("<robot").unwrap();
    let laughs = format!(
        "{}<!DOCTYPE robot [<!ENTITY a \"aaaaaaaaaa\"><!ENTITY b \"&a;&a;&a;&a;&a;&a;&a;&a;\">]>\n{}",
        &PANDA_URDF[..i],
        PANDA_URDF[i..].replacen("name=\"panda_link1\"", "name=\"&b;\"", 1)
    );
    expect(
        &with_urdf(&laughs, panda_chain()),
        "/arms/0/model/urdf",
        &[
            "document type declaration",
            "line 6",
            "no entity is expanded",
        ],
    );
}

#[test]
fn unknown_names_list_the_nearest() {
    let mut chain = panda_chain();
    chain["tip_link"] = json!("panda_hnad");
    expect(
        &with_urdf(PANDA_URDF, chain),
        "/arms/0/model/tip_link",
        &["no link \"panda_hnad\"", "\"panda_hand\""],
    );
    let mut chain = panda_chain();
    chain["base_link"] = json!("panda_link_0");
    expect(
        &with_urdf(PANDA_URDF, chain),
        "/arms/0/model/base_link",
        &["\"panda_link0\""],
    );
    let mut chain = panda_chain();
    chain["locked_joints"] = json!({"panda_finger_joint_1": 0.03});
    expect(
        &with_urdf(PANDA_URDF, chain),
        "/arms/0/model/locked_joints/panda_finger_joint_1",
        &["no joint", "\"panda_finger_joint1\""],
    );
    let dangling = PANDA_URDF.replacen(
        "<parent link=\"panda_link3\"/>",
        "<parent link=\"panda_link33\"/>",
        1,
    );
    expect(
        &with_urdf(&dangling, panda_chain()),
        "/arms/0/model/urdf",
        &[
            "parent link \"panda_link33\" does not exist",
            "\"panda_link3\"",
        ],
    );
}

#[test]
fn a_tip_that_does_not_descend_from_the_base() {
    let mut chain = panda_chain();
    chain["base_link"] = json!("panda_link3");
    chain["tip_link"] = json!("panda_link1");
    expect(
        &with_urdf(PANDA_URDF, chain),
        "/arms/0/model/tip_link",
        &["does not descend from base_link \"panda_link3\""],
    );
}

#[test]
fn floating_and_planar_joints_on_the_chain_are_refused() {
    for kind in ["floating", "planar"] {
        let text = PANDA_URDF.replacen(
            "<joint name=\"panda_joint3\" type=\"revolute\">",
            &format!("<joint name=\"panda_joint3\" type=\"{kind}\">"),
            1,
        );
        expect(
            &with_urdf(&text, panda_chain()),
            "/arms/0/model/urdf",
            &["panda_joint3", kind, "revolute, continuous or prismatic"],
        );
    }
}

#[test]
fn a_mimic_joint_on_the_chain_must_be_locked() {
    let text = PANDA_URDF.replacen(
        "<joint name=\"panda_joint7\" type=\"revolute\">",
        "<joint name=\"panda_joint7\" type=\"revolute\"><mimic joint=\"panda_joint6\"/>",
        1,
    );
    expect(
        &with_urdf(&text, panda_chain()),
        "/arms/0/model/urdf",
        &["panda_joint7", "mimics \"panda_joint6\"", "locked_joints"],
    );
}

#[test]
fn two_parents_and_cycles_are_refused() {
    // panda_link5 as the child of a second joint.
    let extra = "<joint name=\"extra\" type=\"fixed\"><parent link=\"panda_link1\"/><child link=\"panda_link5\"/></joint></robot>";
    let text = PANDA_URDF.replacen("</robot>", extra, 1);
    expect(
        &with_urdf(&text, panda_chain()),
        "/arms/0/model/urdf",
        &[
            "link \"panda_link5\" has two parents",
            "panda_joint5",
            "extra",
        ],
    );
    // A cycle: the root gets a parent from below.
    let cycle = "<joint name=\"back\" type=\"fixed\"><parent link=\"panda_link2\"/><child link=\"panda_link0\"/></joint></robot>";
    let text = PANDA_URDF.replacen("</robot>", cycle, 1);
    expect(
        &with_urdf(&text, panda_chain()),
        "/arms/0/model/urdf",
        &["cycle"],
    );
}

#[test]
fn fewer_than_six_joints() {
    let mut chain = panda_chain();
    chain["tip_link"] = json!("panda_link5");
    expect(
        &with_urdf(PANDA_URDF, chain),
        "/arms/0/model/tip_link",
        &["5 moving joints", "at least 6"],
    );
    // Locking a chain joint removes a degree of freedom too.
    let mut chain = panda_chain();
    chain["tip_link"] = json!("panda_link6");
    chain["locked_joints"]["panda_joint2"] = json!(0.1);
    expect(
        &with_urdf(PANDA_URDF, chain),
        "/arms/0/model/tip_link",
        &["5 moving joints"],
    );
}

#[test]
fn per_arm_vectors_have_the_arm_length() {
    let mut v = serde_json::to_value(preset("panda_ur5")).unwrap();
    v["arms"][0]["q0"] = json!([0.0, 0.1, 0.2, -1.0, 0.4, 1.5]);
    expect(
        &v,
        "/arms/0/q0",
        &["7 values expected", "panda_joint7", "got 6"],
    );
    let mut v = serde_json::to_value(preset("panda_ur5")).unwrap();
    v["arms"][1]["friction"] = json!(vec![0.0; 7]);
    expect(&v, "/arms/1/friction", &["6 values expected", "got 7"]);
    let mut v = serde_json::to_value(preset("panda_ur5")).unwrap();
    v["controller"]["kd"] = json!(vec![1.0; 7]);
    expect(&v, "/controller/kd", &["n_1 + n_2 = 13"]);
    let mut v = serde_json::to_value(preset("panda_ur5")).unwrap();
    v["controller"]["gravity_compensation"]["link_mass_scale"] = json!(vec![1.0; 12]);
    expect(
        &v,
        "/controller/gravity_compensation/link_mass_scale",
        &["13 values expected"],
    );
    // Equal arms may share one n-vector of K_d.
    let mut v = serde_json::to_value(preset("panda_pair")).unwrap();
    v["controller"]["kd"] = json!([45.0, 0.33, 23.0, 10.0, 0.63, 0.58, 0.074]);
    v["sim"]["duration"] = json!(0.01);
    let s: coopsim_api::Scenario = serde_json::from_value(v).unwrap();
    assert_eq!(
        Simulation::new(&s).unwrap().controller.kd.as_slice()[7..14],
        [45.0, 0.33, 23.0, 10.0, 0.63, 0.58, 0.074]
    );
}

#[test]
fn urdf_file_is_for_the_command_line_only() {
    let mut v = serde_json::to_value(preset("panda_pair")).unwrap();
    v["arms"][0]["model"] = json!({"urdf_file": "panda.urdf", "tip_link": "panda_hand"});
    expect(&v, "/arms/0/model/urdf_file", &["only the command line"]);
    v["arms"][0]["model"] = json!({"urdf_file": "panda.urdf", "builtin": "panda"});
    expect(&v, "/arms/0/model", &["exactly one of"]);
}

#[test]
fn a_massless_distal_body_is_a_clear_error_at_the_start() {
    // Remove every inertial of the links the last joint moves: M is singular at q0.
    let mut text = PANDA_URDF.to_string();
    for link in [
        "panda_link7",
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
    ] {
        let start = text.find(&format!("<link name=\"{link}\">")).unwrap();
        let end = start + text[start..].find("</link>").unwrap();
        let body = &text[start..end];
        if let (Some(a), Some(b)) = (body.find("<inertial>"), body.find("</inertial>")) {
            let cut = body[a..b + "</inertial>".len()].to_string();
            text = text.replacen(&cut, "", 1);
        }
    }
    expect(
        &with_urdf(&text, panda_chain()),
        "/arms/0/model",
        &[
            "mass matrix of arm 1 is singular",
            "panda_joint7",
            "panda_link7",
        ],
    );
}

#[test]
fn odd_inertias_are_warnings_with_the_numbers() {
    // A link inertia that violates the triangle inequality (like the PUMA's link 3).
    let text = PANDA_URDF.replacen(
        "ixx=\"0.001\" ixy=\"0\" ixz=\"0\" iyy=\"0.0025\" iyz=\"0\" izz=\"0.0017\"",
        "ixx=\"0.001\" ixy=\"0\" ixz=\"0\" iyy=\"0.0045\" iyz=\"0\" izz=\"0.0017\"",
        1,
    );
    assert_ne!(
        text, PANDA_URDF,
        "the hand's inertia line must be in the file"
    );
    let mut v = with_urdf(&text, panda_chain());
    v["sim"]["duration"] = json!(0.01);
    let s: coopsim_api::Scenario = serde_json::from_value(v).unwrap();
    let r = run(&s);
    let w = r
        .warnings
        .iter()
        .find(|w| w.contains("panda_hand"))
        .unwrap_or_else(|| panic!("no inertia warning in {:?}", r.warnings));
    assert!(
        w.contains("triangle inequality") && w.contains("4.5"),
        "{w}"
    );
}

#[test]
fn an_oversized_document_is_refused_before_it_is_read() {
    let huge = format!(
        "{}<!--{}-->",
        PANDA_URDF,
        "x".repeat(coopsim_api::MAX_URDF_BYTES)
    );
    let v = with_urdf(&huge, panda_chain());
    let e = coopsim_api::scenario_from_value(v).unwrap_err();
    assert_eq!(e.first().field, "/arms/0/model/urdf");
    assert!(
        e.first().problem.contains("more than the 2097152 accepted"),
        "{e}"
    );
}
