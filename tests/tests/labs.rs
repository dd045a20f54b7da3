//! The teaching labs: every shipped lab parses and validates, variants are deterministic,
//! and the answers of the reference variant (seed 0) and of a student variant match the
//! paper's closed forms that the questions ask the student to use by hand.

use coopsim_api::{AnswerValue, Lab, LabVariant, Verdict};
use coopsim_sim::labs;
use coopsim_tests::*;

/// The closed forms are exact at the equilibrium; the runs settle to it within their
/// duration to about 1e-9 in position and 1e-6 N in force (the reference-run bounds).
const SETTLED_E: f64 = 1e-8;
const SETTLED_H: f64 = 1e-5;

fn value(v: &LabVariant, path: &str) -> f64 {
    v.values
        .iter()
        .find(|x| x.path == path)
        .unwrap_or_else(|| panic!("no variant value {path}"))
        .value
}

fn num(a: &coopsim_api::LabAnswers, id: &str) -> f64 {
    match &a.answers[id] {
        AnswerValue::Number(x) => *x,
        other => panic!("{id}: not a number: {other:?}"),
    }
}

fn choice(a: &coopsim_api::LabAnswers, id: &str) -> String {
    match &a.answers[id] {
        AnswerValue::Choice(c) => c.clone(),
        other => panic!("{id}: not a choice: {other:?}"),
    }
}

fn lab(id: &str) -> Lab {
    labs::lab(id).unwrap_or_else(|| panic!("no lab {id}"))
}

/// Seeds to check: the reference variant and two students.
fn seeds() -> [u64; 3] {
    [
        0,
        labs::seed_of("ada.lovelace"),
        labs::seed_of("student-17"),
    ]
}

#[test]
fn six_labs_ship_and_validate() {
    assert_eq!(labs::LAB_FILES.len(), 6);
    let all = labs::labs();
    assert_eq!(all.len(), 6, "every shipped lab parses and validates");
    let mut ids: Vec<&str> = all.iter().map(|l| l.id.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 6, "lab ids are unique");
    for text in labs::LAB_FILES {
        labs::parse(text).unwrap();
    }
    for l in &all {
        assert!(
            l.minutes[0] >= 30 && l.minutes[1] <= 60,
            "{}: {:?}",
            l.id,
            l.minutes
        );
        assert!(!l.questions.is_empty() && !l.goals.is_empty(), "{}", l.id);
    }
}

#[test]
fn variants_are_deterministic_and_in_range() {
    let l = lab("inconsistent-setpoints");
    let a = labs::variant(&l, labs::seed_of(" student-17 "), Some("student-17")).unwrap();
    let b = labs::variant(&l, labs::seed_of("student-17"), Some("student-17")).unwrap();
    assert_eq!(a, b, "the same id (blanks trimmed) gives the same variant");
    let c = labs::variant(&l, labs::seed_of("student-18"), None).unwrap();
    assert_ne!(a.values, c.values);
    assert_eq!(
        a.values.len(),
        l.variant.len(),
        "one value per varied parameter"
    );
    for (v, p) in a.values.iter().zip(&l.variant) {
        assert_eq!(v.path, p.path, "the values in the lab's order");
        assert!(v.value >= p.low && v.value <= p.high, "{v:?}");
        let scaled = v.value * 10f64.powi(p.decimals as i32);
        assert!(
            (scaled - scaled.round()).abs() < 1e-6,
            "{v:?} has {} decimals",
            p.decimals
        );
    }
    // The seed is a pure function of the id: FNV-1a, here checked against an independent
    // computation (Python: h ^= b; h *= 0x100000001b3 mod 2^64, from 0xcbf29ce484222325).
    assert_eq!(labs::seed_of("ada.lovelace"), 0xb22e_cc06_6eb2_1b58);
    // Seed 0 is the base scenario unchanged.
    let r = labs::variant(&l, 0, None).unwrap();
    let base = serde_json::to_value(preset("inconsistent_pd")).unwrap();
    assert_eq!(
        r.values[0].value,
        base["controller"]["kp_pos"][0].as_f64().unwrap()
    );
}

#[test]
fn lab1_answers_follow_14_15_and_33() {
    let l = lab("task-space");
    for seed in seeds() {
        let (v, a) = labs::answers_of(&l, seed).unwrap();
        let p_rd_x = value(&v, "/setpoint/p_rd/0");
        let p_ad_z = value(&v, "/setpoint/p_ad/2");
        assert_close("q1 box centre z", &[num(&a, "q1")], &[p_ad_z], 1e-6, 0.0);
        assert_close(
            "q2 e_1x = -p_rd/2",
            &[num(&a, "q2")],
            &[-p_rd_x / 2.0],
            SETTLED_E,
            0.0,
        );
        assert_close("q3 p_rd - p_r", &[num(&a, "q3")], &[p_rd_x], SETTLED_E, 0.0);
        assert!(num(&a, "q4") < 1e-6);
        assert_eq!(choice(&a, "q5"), "B");
    }
}

#[test]
fn lab2_answers_follow_26_and_33() {
    let l = lab("inconsistent-setpoints");
    for seed in seeds() {
        let (v, a) = labs::answers_of(&l, seed).unwrap();
        let kp_x = value(&v, "/controller/kp_pos/0");
        let (px, py) = (value(&v, "/setpoint/p_rd/0"), value(&v, "/setpoint/p_rd/1"));
        assert_close("q1 (33)", &[num(&a, "q1")], &[-px / 2.0], SETTLED_E, 0.0);
        assert_close(
            "q2 (26)",
            &[num(&a, "q2")],
            &[-kp_x * px / 2.0],
            SETTLED_H,
            0.0,
        );
        assert_close(
            "q3 (26) y",
            &[num(&a, "q3")],
            &[-800.0 * py / 2.0],
            SETTLED_H,
            0.0,
        );
        assert!(num(&a, "q4") < 1e-6, "(43)");
        assert_close(
            "q5 (26), 1600",
            &[num(&a, "q5")],
            &[-1600.0 * px / 2.0],
            SETTLED_H,
            0.0,
        );
    }
}

#[test]
fn lab3_answers_follow_26_with_sigma() {
    let l = lab("kinetostatic-filtering");
    for seed in seeds() {
        let (v, a) = labs::answers_of(&l, seed).unwrap();
        let px = value(&v, "/setpoint/p_rd/0");
        assert_close("q1", &[num(&a, "q1")], &[-800.0 * px / 2.0], SETTLED_H, 0.0);
        assert_close("q2 Sigma = 0", &[num(&a, "q2")], &[0.0], SETTLED_H, 0.0);
        // q3: the moment of step 3 equals step 1's (Sigma only scales each component).
        let (_, r1) = (
            0,
            labs::run_step(&v, 1, &mut coopsim_sim::NoObserver).unwrap(),
        );
        let m1 = r1["summary"]["final"]["h_int"][3].as_f64().unwrap();
        assert!(m1.abs() > 1e-3, "the internal moment is not trivial: {m1}");
        assert_close("q3 moment kept", &[num(&a, "q3")], &[m1], SETTLED_H, 0.0);
        assert!(num(&a, "q4") < 1e-6);
    }
}

#[test]
fn lab4_answers_follow_58() {
    let l = lab("internal-force-feedback");
    for seed in seeds() {
        let (v, a) = labs::answers_of(&l, seed).unwrap();
        let hd = value(&v, "/controller/force_feedback/h_int_d/0");
        let px = value(&v, "/setpoint/p_rd/0");
        let law20 = -800.0 * px / 2.0;
        assert_close(
            "q1 (58), Sigma = 0",
            &[num(&a, "q1")],
            &[hd],
            SETTLED_H,
            0.0,
        );
        assert_close(
            "q2 (58), K_f = I",
            &[num(&a, "q2")],
            &[hd + law20 / 2.0],
            SETTLED_H,
            0.0,
        );
        assert_close(
            "q3 (58), K_f = 0.5",
            &[num(&a, "q3")],
            &[hd + law20 / 1.5],
            1e-4,
            0.0,
        );
        assert_eq!(choice(&a, "q4"), "B", "K_f > I diverges");
    }
}

#[test]
fn lab5_answers_follow_61c_and_62c() {
    let l = lab("imperfect-gravity");
    for seed in seeds() {
        let (v, a) = labs::answers_of(&l, seed).unwrap();
        let m_hat = value(&v, "/controller/gravity_compensation/object_mass");
        let kz = value(&v, "/controller/kp_pos/2");
        let sag = (3.0 - m_hat) * 9.81 / (2.0 * kz);
        assert_close("q1 (61c)", &[num(&a, "q1")], &[sag], SETTLED_E, 0.0);
        assert_close(
            "q2 no internal force",
            &[num(&a, "q2")],
            &[0.0],
            SETTLED_H,
            0.0,
        );
        assert!(num(&a, "q3").abs() > 0.1, "link errors squeeze the object");
        assert_close("q3 vs (62c)", &[num(&a, "q3")], &[num(&a, "q4")], 1e-5, 0.0);
    }
}

#[test]
fn lab6_answers_follow_53_and_44() {
    let l = lab("quaternion-equilibria");
    for seed in seeds() {
        let (v, a) = labs::answers_of(&l, seed).unwrap();
        let kpo = value(&v, "/controller/kp_ori");
        // At t = 0 the arms are at rest with both tool frames at the object point and
        // the set-point turned by 0.05 rad, on the antipodal branch: each end-effector
        // error has eta = -cos(0.025), |eps| = sin(0.025), so (44) gives exactly
        // V = 2 k_pO [(1 + cos 0.025)^2 + sin^2 0.025] = 4 k_pO (1 + cos 0.025), just
        // below 8 k_pO (53). The preset's q0 closes the grasp to about 1e-11.
        const START_CLOSURE: f64 = 1e-9;
        assert_close(
            "q1 V = 4 k_pO (1 + cos 0.025), next to 8 k_pO (53)",
            &[num(&a, "q1")],
            &[4.0 * kpo * (1.0 + (0.05f64 / 2.0).cos())],
            0.0,
            START_CLOSURE,
        );
        assert!(
            num(&a, "q2") < 1e-6,
            "the stable equilibrium is reached: V -> 0"
        );
        assert!(num(&a, "q3").abs() < 1e-6, "V never increases (44)");
        assert_eq!(choice(&a, "q4"), "A");
    }
}

#[test]
fn checking_says_right_wrong_and_how_far() {
    let l = lab("inconsistent-setpoints");
    let (_, a) = labs::answers_of(&l, 0).unwrap();
    let q = &l.questions[1];
    let x = num(&a, &q.id);
    let (ok, off) = labs::check(q, &a.answers[&q.id], &format!("{:.3}", x * 1.005));
    assert_eq!(ok, Verdict::Right);
    assert!((off.unwrap() - 0.005).abs() < 1e-3);
    let (bad, off) = labs::check(q, &a.answers[&q.id], &format!("{}", x * 1.2));
    assert_eq!(bad, Verdict::Wrong);
    assert!((off.unwrap() - 0.2).abs() < 1e-9);
    assert_eq!(
        labs::check(q, &a.answers[&q.id], "about 2").0,
        Verdict::Unreadable
    );
    assert_eq!(labs::check(q, &a.answers[&q.id], "").0, Verdict::Unreadable);
    // A decimal comma is read as a decimal point.
    assert_eq!(
        labs::check(q, &a.answers[&q.id], &format!("{x}").replace('.', ",")).0,
        Verdict::Right
    );
    let c = l.questions.iter().find(|q| q.id == "q5").unwrap();
    assert_eq!(
        labs::check(c, &AnswerValue::Choice("B".into()), " b ").0,
        Verdict::Right
    );
}

#[test]
fn bad_labs_name_the_field() {
    let mut v: serde_json::Value = serde_json::from_str(labs::LAB_FILES[1]).unwrap();
    v["questions"][0]["answer"]["step"] = serde_json::json!(9);
    let e = labs::parse(&v.to_string()).unwrap_err();
    assert_eq!(e.first().field, "/questions/0/answer");
    let mut v: serde_json::Value = serde_json::from_str(labs::LAB_FILES[1]).unwrap();
    v["steps"][1]["edits"] = serde_json::json!({"/controller/kp_pos/7": 1.0});
    let e = labs::parse(&v.to_string()).unwrap_err();
    assert!(e.first().field.starts_with("/steps/1/edits"), "{e}");
    let mut v: serde_json::Value = serde_json::from_str(labs::LAB_FILES[1]).unwrap();
    v["questions"][1]
        .as_object_mut()
        .unwrap()
        .remove("tolerance");
    let e = labs::parse(&v.to_string()).unwrap_err();
    assert_eq!(e.first().field, "/questions/1/tolerance");
    let mut v: serde_json::Value = serde_json::from_str(labs::LAB_FILES[1]).unwrap();
    v["steps"][0]["edits"] = serde_json::json!({"/controller/sigma/0": 3.0});
    let e = labs::parse(&v.to_string()).unwrap_err();
    assert!(e.first().problem.contains("/controller/sigma/0"), "{e}");
}

#[test]
fn a_progress_file_is_graded_against_the_sheet_row() {
    let l = lab("inconsistent-setpoints");
    let student = "grace.hopper";
    let seed = labs::seed_of(student);
    let (v, a) = labs::answers_of(&l, seed).unwrap();
    let header = labs::sheet_columns(&l);
    let row = labs::sheet_row(student, &v, &a);
    assert_eq!(header.len(), row.len());
    let expected = labs::answers_from_row(&l, &header, &row);
    assert_eq!(expected, a.answers, "the sheet's digits read back exactly");
    let mut answers = std::collections::BTreeMap::new();
    answers.insert("q1".to_string(), format!("{:.6}", num(&a, "q1")));
    answers.insert("q2".to_string(), format!("{}", num(&a, "q2") * 1.3));
    answers.insert("q3".to_string(), "no idea".to_string());
    let progress = coopsim_api::LabProgress {
        format: coopsim_api::LAB_PROGRESS_FORMAT.into(),
        lab: l.id.clone(),
        student: student.into(),
        seed,
        answers,
        tries: Default::default(),
        steps_done: vec![1],
        saved_at: None,
    };
    let g = labs::grade(&l, &expected, &progress);
    assert_eq!(g.right, 1);
    assert_eq!(g.questions, 5);
    assert_eq!(g.verdicts["q1"], "right");
    assert_eq!(g.verdicts["q2"], "wrong");
    assert_eq!(g.verdicts["q3"], "unreadable");
    assert_eq!(g.verdicts["q4"], "unanswered");
}

/// A student id is trimmed as JavaScript's `String.trim` trims it (the page), also in the
/// server and the CLI: a class list saved as "UTF-8 with BOM" starts with U+FEFF, which
/// Rust's `str::trim` keeps, so the first student got another seed on the sheet than in
/// the page (found in review). U+0085, which JavaScript keeps, is kept.
#[test]
fn a_student_id_is_trimmed_as_the_page_trims_it() {
    use coopsim_sim::labs::{seed_of, student_id};
    assert_eq!(student_id("\u{feff}ada.lovelace"), "ada.lovelace");
    assert_eq!(student_id(" \t ada.lovelace \r\n\u{2003}"), "ada.lovelace");
    assert_eq!(seed_of("\u{feff}ada.lovelace"), seed_of("ada.lovelace"));
    assert_eq!(student_id("\u{85}ada\u{85}"), "\u{85}ada\u{85}");
    assert_ne!(seed_of("\u{85}ada"), seed_of("ada"));
}
