//! Robot algorithms against `puma560_dynamics.json` (Pinocchio 4.1, cross-checked with
//! roboticstoolbox-python to 1e-14): 16 states, 8 with identity base/tool and 8 with offsets.

use coopsim_sim::robot::*;
use coopsim_sim::spatial::*;
use coopsim_tests::*;

/// Half a unit in the 12th significant digit: the fixture prints every number (inputs
/// included) with 12 significant digits, so each value carries this rounding.
fn half_ulp12(x: f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    0.5 * 10f64.powi(x.abs().log10().floor() as i32 - 11)
}

/// Floating-point slack of our own evaluation (a few hundred flops on O(1) values).
const EVAL_SLACK: f64 = 1e-13;

/// Compares `f(q, qd, qdd)` with the fixture. The tolerance of each component is the
/// first-order effect of the fixture's input rounding (sensitivities by central
/// differences of `f`), plus the rounding of the printed output, plus `EVAL_SLACK`.
/// Where the inputs are exact this reduces to about 1e-12 relative.
#[track_caller]
fn check(what: &str, x: &[f64; 18], expected: &[f64], f: &dyn Fn(&[f64; 18]) -> Vec<f64>) {
    let y = f(x);
    assert_eq!(y.len(), expected.len(), "{what}: length");
    let mut tol: Vec<f64> = expected
        .iter()
        .map(|e| 2.0 * half_ulp12(*e) + EVAL_SLACK)
        .collect();
    for k in 0..18 {
        let dx = half_ulp12(x[k]);
        if dx == 0.0 {
            continue;
        }
        let h = 1e-6 * x[k].abs().max(1.0);
        let (mut xp, mut xm) = (*x, *x);
        xp[k] += h;
        xm[k] -= h;
        let (yp, ym) = (f(&xp), f(&xm));
        for i in 0..y.len() {
            tol[i] += ((yp[i] - ym[i]) / (2.0 * h)).abs() * dx * 1.5;
        }
    }
    for i in 0..y.len() {
        let err = (y[i] - expected[i]).abs();
        assert!(
            err <= tol[i],
            "{what}[{i}]: got {:e}, expected {:e}, |diff| = {err:e} > tol {:e}",
            y[i],
            expected[i],
            tol[i]
        );
    }
}

fn pose(v: &serde_json::Value) -> Frame {
    let p = f64s(&v["p"]);
    let q = f64s(&v["q"]);
    Frame::from_quat(
        &Quat::new(q[0], q[1], q[2], q[3]).normalize(),
        Vec3::new(p[0], p[1], p[2]),
    )
}

fn cases() -> Vec<(ArmModel, serde_json::Value)> {
    let fx = fixture_json("puma560_dynamics.json");
    let robot = puma560_spec();
    fx["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let m = ArmModel::from_robot(
                &robot,
                pose(&c["base"]),
                pose(&c["tool"]),
                Vec6::zeros(),
                "",
            )
            .unwrap();
            (m, c.clone())
        })
        .collect()
}

fn v6(c: &serde_json::Value, k: &str) -> Vec6 {
    Vec6::from_column_slice(&f64s(&c[k]))
}

fn row_major(m: &Mat6) -> Vec<f64> {
    m.transpose().as_slice().to_vec()
}

const G: Vec3 = Vec3::new(0.0, 0.0, -9.81);

#[test]
fn all_sixteen_states_match_pinocchio() {
    let cases = cases();
    assert_eq!(cases.len(), 16);
    let split = |x: &[f64; 18]| {
        (
            Vec6::from_column_slice(&x[0..6]),
            Vec6::from_column_slice(&x[6..12]),
            Vec6::from_column_slice(&x[12..18]),
        )
    };
    for (i, (model, c)) in cases.iter().enumerate() {
        let mut x = [0.0; 18];
        x[0..6].copy_from_slice(v6(c, "q").as_slice());
        x[6..12].copy_from_slice(v6(c, "qd").as_slice());
        x[12..18].copy_from_slice(v6(c, "qdd").as_slice());
        let kin_at = |x: &[f64; 18]| {
            let mut kin = ArmKinematics::default();
            forward_kinematics(model, &split(x).0, &mut kin);
            kin
        };
        let tag = |s: &str| format!("case {i} {s}");
        check(
            &tag("tool_position"),
            &x,
            &f64s(&c["tool_position"]),
            &|x| kin_at(x).tool.pos.as_slice().to_vec(),
        );
        check(
            &tag("tool_rotation"),
            &x,
            &f64s(&c["tool_rotation"]),
            &|x| kin_at(x).tool.rot.transpose().as_slice().to_vec(),
        );
        check(&tag("jacobian"), &x, &f64s(&c["jacobian"]), &|x| {
            row_major(&kin_at(x).jacobian)
        });
        check(&tag("jdot_qd"), &x, &f64s(&c["jdot_qd"]), &|x| {
            let (_, qd, _) = split(x);
            rnea(model, &kin_at(x), &qd, &Vec6::zeros(), &Vec3::zeros())
                .1
                .as_slice()
                .to_vec()
        });
        check(&tag("mass_matrix"), &x, &f64s(&c["mass_matrix"]), &|x| {
            row_major(&mass_matrix(model, &kin_at(x)))
        });
        check(
            &tag("gravity_torque"),
            &x,
            &f64s(&c["gravity_torque"]),
            &|x| {
                gravity_torque(model, &kin_at(x), &G, &[1.0; 6])
                    .as_slice()
                    .to_vec()
            },
        );
        check(
            &tag("coriolis_torque"),
            &x,
            &f64s(&c["coriolis_torque"]),
            &|x| {
                let (_, qd, _) = split(x);
                rnea(model, &kin_at(x), &qd, &Vec6::zeros(), &Vec3::zeros())
                    .0
                    .as_slice()
                    .to_vec()
            },
        );
        check(&tag("rnea_torque"), &x, &f64s(&c["rnea_torque"]), &|x| {
            let (_, qd, qdd) = split(x);
            rnea(model, &kin_at(x), &qd, &qdd, &G).0.as_slice().to_vec()
        });
        // Two algorithms, one identity: RNEA = M qdd + C qd + g (no fixture rounding here).
        let kin = kin_at(&x);
        let (_, qd, qdd) = split(&x);
        let m = mass_matrix(model, &kin);
        let cqd = rnea(model, &kin, &qd, &Vec6::zeros(), &Vec3::zeros()).0;
        let g = gravity_torque(model, &kin, &G, &[1.0; 6]);
        let tau = rnea(model, &kin, &qd, &qdd, &G).0;
        assert_close(
            &tag("M qdd + C qd + g"),
            (m * qdd + cqd + g).as_slice(),
            tau.as_slice(),
            EVAL_SLACK,
            1e-13,
        );
        // M is symmetric positive definite.
        assert!(m.cholesky().is_some(), "{}", tag("M not positive definite"));
    }
}
