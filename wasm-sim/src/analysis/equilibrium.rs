//! The paper's steady states next to the simulated ones.
//!
//! * Closed form (virtual sticks `r_i = 0`, equal tool orientations at the grasp, perfect
//!   gravity compensation): (33) position errors, (37)-(38) orientation errors, (40)/(43)
//!   absolute pose reached, (26) or (58) internal wrench.
//! * Numerical (any grasp, imperfect gravity): Newton's method on the 12 joint positions
//!   for the closed-chain constraint (6 equations) plus the consistent form of (61),
//!   `W K_p e = W J^-T (g_e - g_e-hat)` (6 equations), then (62c)
//!   `h_int = h_int,d + (I + K_f)^-1 [Sigma V^+ K_p e - V^+ J^-T (g_e - g_e-hat)]`.
//!
//! * Redundant arms (n_i > 6, SPEC §9) with exact gravity compensation: the task-space
//!   conditions are unchanged, `W K_p e = 0` on the closed chain, but the joint
//!   configuration depends on the transient. Newton's method on the object pose (6
//!   unknowns) solves them; only task-space quantities are predicted. Under imperfect
//!   gravity compensation a redundant arm's self-motion settles where the transient takes
//!   it, so no prediction is made.
//!
//! All use the stable branch `eta~_i >= 0` ({-1, 0} is unstable, (53)-(54)).

use crate::control::grasp::Grasp;
use crate::control::laws::TaskSpaceLaw;
use crate::control::taskspace::{CooperativeSetpoints, ee_error};
use crate::dynamics::arm::gravity_torque;
use crate::dynamics::chain::{ChainData, ChainModel, update_positions};
use crate::dynamics::spatial::*;
use coopsim_api::{ControlLaw, Prediction, PredictionMethod};

/// A grasp counts as a virtual-stick grasp when both tool origins are within this
/// distance of the object point [m] and their orientations agree within this angle [rad].
pub const VIRTUAL_STICK_TOLERANCE: f64 = 1e-12;

/// Newton stops when the largest joint update is below this [rad].
pub const NEWTON_STEP_TOLERANCE: f64 = 1e-13;
/// Most Newton iterations before the prediction is given up.
pub const NEWTON_MAX_ITERATIONS: usize = 60;
/// Central-difference step of the Newton Jacobian [rad]: its O(h^2) error only slows the
/// convergence, it does not move the fixed point.
pub const NEWTON_FD_STEP: f64 = 1e-6;

/// Why no prediction could be made.
pub type PredictionFailure = String;

/// True when the closed form (virtual sticks, R_1 = R_2 at the grasp) applies.
pub fn is_virtual_stick(model: &ChainModel) -> bool {
    let [g1, g2] = &model.grasps;
    g1.pos.norm() <= VIRTUAL_STICK_TOLERANCE
        && g2.pos.norm() <= VIRTUAL_STICK_TOLERANCE
        && quat_angle(&(g1.quat().conjugate() * g2.quat())) <= VIRTUAL_STICK_TOLERANCE
}

/// The prediction for this controller and model; `None` for the zero-torque law.
pub fn predict(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    setpoints: &CooperativeSetpoints,
    q_start: &ChainVec,
) -> Option<Result<Prediction, PredictionFailure>> {
    if ctrl.law == ControlLaw::ZeroTorque {
        return None;
    }
    let exact = ctrl.gravity.enabled && ctrl.gravity.exact;
    if is_virtual_stick(model) && exact {
        return Some(Ok(closed_form(ctrl, setpoints)));
    }
    let n = model.n();
    if n == [6, 6] {
        let q = Vec12::from_fn(|k, _| q_start[k]);
        return Some(numerical(model, ctrl, &q));
    }
    if exact {
        return Some(task_space(model, ctrl, q_start));
    }
    Some(Err(format!(
        "a redundant arm (n = {} and {}) under imperfect gravity compensation settles where its self-motion takes it: the steady state depends on the transient",
        n[0], n[1]
    )))
}

/// (62c)/(58): `h_int,d + (I + K_f)^-1 x`, or `x` without force feedback.
fn with_force_feedback(ctrl: &TaskSpaceLaw, x: Vec6) -> Vec6 {
    match &ctrl.force_feedback {
        Some(ff) => ff.h_int_d + x.component_div(&ff.kf.add_scalar(1.0)),
        None => x,
    }
}

fn as_pairs(e: &Vec12) -> [[f64; 6]; 2] {
    std::array::from_fn(|i| std::array::from_fn(|k| e[6 * i + k]))
}

/// Closed form, virtual-stick case.
pub fn closed_form(ctrl: &TaskSpaceLaw, setpoints: &CooperativeSetpoints) -> Prediction {
    let ee = setpoints.end_effectors();
    // (30)-(31): p_21d and Q_21d = Q_2d * Q_1d^-1 with eta >= 0.
    let p21 = ee.p_d[1] - ee.p_d[0];
    let q21 = positive_scalar(ee.q_d[1] * ee.q_d[0].conjugate());
    // (37): eta~_s = sqrt((1 + eta21)/2), eps~_s = -eps21 / (2 eta~_s); (38) Q~_2 = Q~_1^-1.
    let eta_s = ((1.0 + q21.w) / 2.0).sqrt();
    let eps_s = -q21.imag() / (2.0 * eta_s);
    // (33): p~_1 = -p~_2 = -p_21d / 2.
    let e1 = vec6(&(-p21 * 0.5), &eps_s);
    let e2 = vec6(&(p21 * 0.5), &(-eps_s));
    let e = stack(&e1, &e2);
    // (26): h_int = Sigma V^+ K_p e with V^+ = 1/2 [I, -I].
    let u = ctrl.kp.component_mul(&e);
    let [u1, u2] = halves(&u);
    let h_int = with_force_feedback(ctrl, ctrl.sigma.component_mul(&((u1 - u2) * 0.5)));
    Prediction {
        method: PredictionMethod::ClosedFormVirtualStick,
        ee_errors: as_pairs(&e),
        h_int: h_int.into(),
        q: None,
    }
}

/// Residual of the equilibrium conditions and the pieces (62c) needs.
struct Residual {
    r: Vec12,
    e: Vec12,
    /// The grasp geometry at `q` (for V^+ in (62c)).
    grasp: Grasp,
    /// J^-T (g_e - g_e-hat), per arm stacked.
    jt_inv_dg: Vec12,
}

/// Residual for two 6-joint arms (`q` = the 12 joint positions). `data` is scratch space
/// (a chain's data is kilobytes: made anew and returned for each of the Newton solve's
/// few hundred residuals, it was most of a scenario's set-up time).
fn residual(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    q: &Vec12,
    data: &mut ChainData,
) -> Result<Residual, PredictionFailure> {
    let q = chain_vec(&q.as_slice()[..6], &q.as_slice()[6..]).ok_or("not two 6-joint arms")?;
    update_positions(model, &q, data);
    // Only the gravity torques of the dynamics stage enter the equilibrium conditions.
    for i in 0..2 {
        data.gravity_torque[i] = gravity_torque(
            &model.arms[i],
            &data.kin[i],
            &model.gravity,
            &JVec::repeat(1.0),
        );
    }
    // Stable branch: eta~_i = Q_id . Q_i >= 0.
    let quats: [Quat; 2] =
        std::array::from_fn(|i| same_hemisphere(data.kin[i].tool.quat(), &ctrl.setpoints.q_d[i]));
    let (e, _) = ctrl.errors(data, &quats);
    let dg = TaskSpaceLaw::gravity_true(model, data) - ctrl.gravity_estimate(model, data);
    let dgs = halves(&Vec12::from_fn(|k, _| dg[k]));
    let mut jt_inv_dg = Vec12::zeros();
    for i in 0..2 {
        let j6: Mat6 = data.kin[i].jacobian.fixed_view::<6, 6>(0, 0).into_owned();
        let lu = j6.transpose().lu();
        let x = lu.solve(&dgs[i]).ok_or_else(|| {
            format!(
                "the Jacobian of arm {} is singular at the equilibrium: (61c) needs J^-T",
                i + 1
            )
        })?;
        jt_inv_dg.fixed_rows_mut::<6>(6 * i).copy_from(&x);
    }
    let u = ctrl.kp.component_mul(&e);
    let mut r = Vec12::zeros();
    r.fixed_rows_mut::<6>(0).copy_from(&data.drift);
    r.fixed_rows_mut::<6>(6)
        .copy_from(&(data.grasp.w(&u) - data.grasp.w(&jt_inv_dg)));
    Ok(Residual {
        r,
        e,
        grasp: data.grasp,
        jt_inv_dg,
    })
}

/// Numerical equilibrium of two 6-joint arms by damped Newton from `q_start`.
pub fn numerical(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    q_start: &Vec12,
) -> Result<Prediction, PredictionFailure> {
    let mut q = *q_start;
    let data = &mut ChainData::default();
    let mut res = residual(model, ctrl, &q, data)?;
    let mut converged = false;
    for _ in 0..NEWTON_MAX_ITERATIONS {
        let mut jac = Mat12::zeros();
        for k in 0..12 {
            let (mut qp, mut qm) = (q, q);
            qp[k] += NEWTON_FD_STEP;
            qm[k] -= NEWTON_FD_STEP;
            let col = (residual(model, ctrl, &qp, data)?.r - residual(model, ctrl, &qm, data)?.r)
                / (2.0 * NEWTON_FD_STEP);
            jac.set_column(k, &col);
        }
        let step = jac
            .lu()
            .solve(&(-res.r))
            .ok_or("the equilibrium equations are singular (Newton Jacobian)")?;
        // Backtracking on |r| keeps Newton from jumping to another branch of the IK.
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            let trial = q + step * alpha;
            if let Ok(r) = residual(model, ctrl, &trial, data)
                && r.r.norm() < res.r.norm() * (1.0 - 1e-4 * alpha) + 1e-300
            {
                accepted = Some((trial, r));
                break;
            }
            alpha *= 0.5;
        }
        let small = step.amax() * alpha < NEWTON_STEP_TOLERANCE;
        match accepted {
            Some((trial, r)) => {
                q = trial;
                res = r;
            }
            None => {
                // No decrease possible: we are at the residual's floating-point floor.
                converged = step.amax() < 1e-9;
                break;
            }
        }
        if small {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(format!(
            "Newton's method did not converge (residual {:e})",
            res.r.norm()
        ));
    }
    let u = ctrl.kp.component_mul(&res.e);
    let x = ctrl.sigma.component_mul(&res.grasp.v_pinv(&u)) - res.grasp.v_pinv(&res.jt_inv_dg);
    Ok(Prediction {
        method: PredictionMethod::Numerical,
        ee_errors: as_pairs(&res.e),
        h_int: with_force_feedback(ctrl, x).into(),
        q: Some(q.as_slice().to_vec()),
    })
}

/// Errors (21) and `W K_p e` with the tool frames placed by the object pose `x_w_o`.
fn task_space_residual(model: &ChainModel, ctrl: &TaskSpaceLaw, x_w_o: &Frame) -> (Vec6, Vec12) {
    let sp = &ctrl.setpoints;
    let tools = [
        x_w_o.compose(&model.grasps[0]),
        x_w_o.compose(&model.grasps[1]),
    ];
    let mut e = Vec12::zeros();
    for i in 0..2 {
        let q = same_hemisphere(tools[i].quat(), &sp.q_d[i]);
        let (ei, _) = ee_error(&sp.p_d[i], &sp.q_d[i], &tools[i].pos, &q);
        e.fixed_rows_mut::<6>(6 * i).copy_from(&ei);
    }
    let grasp =
        crate::control::grasp::Grasp::new(tools[0].pos - x_w_o.pos, tools[1].pos - x_w_o.pos);
    (grasp.w(&ctrl.kp.component_mul(&e)), e)
}

/// The object pose moved by `d = [dp; dtheta]` (world axes).
fn moved(x: &Frame, d: &Vec6) -> Frame {
    let dtheta = ang(d);
    let angle = dtheta.norm();
    let rot = if angle > 0.0 {
        axis_angle_matrix(&(dtheta / angle), angle) * x.rot
    } else {
        x.rot
    };
    Frame::new(rot, x.pos + lin(d))
}

/// Task-space equilibrium `W K_p e = 0` by damped Newton on the object pose, from the
/// object pose at `q_start` (redundant arms, exact gravity compensation).
pub fn task_space(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    q_start: &ChainVec,
) -> Result<Prediction, PredictionFailure> {
    let mut data = ChainData::default();
    update_positions(model, q_start, &mut data);
    let mut x = data.object;
    let (mut r, mut e) = task_space_residual(model, ctrl, &x);
    let mut converged = false;
    for _ in 0..NEWTON_MAX_ITERATIONS {
        let mut jac = Mat6::zeros();
        for k in 0..6 {
            let mut d = Vec6::zeros();
            d[k] = NEWTON_FD_STEP;
            let rp = task_space_residual(model, ctrl, &moved(&x, &d)).0;
            let rm = task_space_residual(model, ctrl, &moved(&x, &(-d))).0;
            jac.set_column(k, &((rp - rm) / (2.0 * NEWTON_FD_STEP)));
        }
        let step = jac
            .lu()
            .solve(&(-r))
            .ok_or("the task-space equilibrium equations are singular (Newton Jacobian)")?;
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            let trial = moved(&x, &(step * alpha));
            let (rt, et) = task_space_residual(model, ctrl, &trial);
            if rt.norm() < r.norm() * (1.0 - 1e-4 * alpha) + 1e-300 {
                accepted = Some((trial, rt, et));
                break;
            }
            alpha *= 0.5;
        }
        let small = step.amax() * alpha < NEWTON_STEP_TOLERANCE;
        match accepted {
            Some((trial, rt, et)) => {
                x = trial;
                r = rt;
                e = et;
            }
            None => {
                converged = step.amax() < 1e-9;
                break;
            }
        }
        if small {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(format!(
            "Newton's method on the object pose did not converge (residual {:e})",
            r.norm()
        ));
    }
    let tools = [x.compose(&model.grasps[0]), x.compose(&model.grasps[1])];
    let grasp = crate::control::grasp::Grasp::new(tools[0].pos - x.pos, tools[1].pos - x.pos);
    let u = ctrl.kp.component_mul(&e);
    let h_int = with_force_feedback(ctrl, ctrl.sigma.component_mul(&grasp.v_pinv(&u)));
    Ok(Prediction {
        method: PredictionMethod::NumericalTaskSpace,
        ee_errors: as_pairs(&e),
        h_int: h_int.into(),
        q: None,
    })
}
