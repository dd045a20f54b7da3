//! The paper's regulators: PD + gravity compensation (20), kinetostatic filtering (24),
//! internal-force feedback (55)-(56), imperfect gravity compensation (60), and a
//! zero-torque law for passive tests.

use crate::control::taskspace::{EndEffectorSetpoints, ee_error};
use crate::dynamics::arm::{gravity_torque, potential_energy};
use crate::dynamics::chain::{ChainData, ChainModel};
use crate::dynamics::spatial::*;
use crate::sim::rng::Rng;
use coopsim_api::{ControlLaw, ForceFeedbackMode, QuaternionBranch};

/// Internal-force feedback (55)-(56).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceFeedback {
    /// Diagonal of K_f.
    pub kf: Vec6,
    /// h_int,d [N, N m].
    pub h_int_d: Vec6,
    pub mode: ForceFeedbackMode,
    /// Sensor noise standard deviations (sampled mode) [N, N m].
    pub noise_std: Vec6,
    /// Low-pass time constant (sampled mode) [s]; 0 = none.
    pub lowpass_time_constant: f64,
    pub seed: u64,
}

impl ForceFeedback {
    /// Per-component multiplier of the sampled loop `y_{k+1} = (1 - a(1 + kf)) y_k + ...`
    /// (a = dt / (T + dt) of the low-pass, a = 1 without it). The loop is stable iff every
    /// |multiplier| < 1; without low-pass that is kf < 1.
    pub fn sampled_multipliers(&self, dt: f64) -> Vec6 {
        let a = dt / (self.lowpass_time_constant + dt);
        self.kf.map(|k| 1.0 - a * (1.0 + k))
    }
}

/// The controller's gravity model: g_e-hat = g-hat + J^T W^+ g_o-hat (60).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityCompensation {
    pub enabled: bool,
    /// Estimated object mass [kg].
    pub object_mass: f64,
    /// Body-mass factors of the controller's arm models (per arm, n_i used).
    pub link_mass_scale: [JVec; 2],
    /// True when the estimate equals the true model (perfect compensation).
    pub exact: bool,
}

/// The immutable controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Controller {
    pub law: ControlLaw,
    /// Diagonal of K_p = diag(K_pP, k_pO I, K_pP, k_pO I) (task space).
    pub kp: Vec12,
    /// Diagonal of K_d (joint space, stacked n_1 + n_2).
    pub kd: ChainVec,
    /// Diagonal of Sigma.
    pub sigma: Vec6,
    pub force_feedback: Option<ForceFeedback>,
    pub gravity: GravityCompensation,
    pub setpoints: EndEffectorSetpoints,
    pub branch: QuaternionBranch,
    /// Torque limits when saturation is on (stacked).
    pub saturation: Option<ChainVec>,
}

/// The controller's state: quaternion signs, sampled force measurement, noise generator.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerState {
    /// Sign references of Q_1, Q_2: each evaluation flips Q_i into their hemisphere.
    pub q_ref: [Quat; 2],
    /// Filtered h_int measurement of the previous control period (sampled mode).
    pub h_int_meas: Vec6,
    pub rng: Rng,
}

impl ControllerState {
    /// Chooses the initial signs of Q_i from the branch (SPEC §6): `eta~_i >= 0`
    /// ("shortest") or `<= 0` ("antipodal"), with `eta~_i = Q_id . Q_i`.
    pub fn new(ctrl: &Controller, data: &ChainData) -> Self {
        let q_ref = std::array::from_fn(|i| {
            let q = data.kin[i].tool.quat();
            let eta = ctrl.setpoints.q_d[i].dot(&q);
            let flip = match ctrl.branch {
                QuaternionBranch::Shortest => eta < 0.0,
                QuaternionBranch::Antipodal => eta > 0.0,
            };
            if flip { -q } else { q }
        });
        let seed = ctrl.force_feedback.map(|f| f.seed).unwrap_or(0);
        Self {
            q_ref,
            h_int_meas: Vec6::zeros(),
            rng: Rng::new(seed),
        }
    }

    /// Records a new force measurement (sampled mode): noise, then first-order low-pass.
    pub fn measure(&mut self, ff: &ForceFeedback, h_int: &Vec6, dt: f64, first: bool) {
        let mut m = *h_int;
        for k in 0..6 {
            if ff.noise_std[k] > 0.0 {
                m[k] += ff.noise_std[k] * self.rng.normal();
            }
        }
        if first {
            self.h_int_meas = m;
        } else {
            let a = dt / (ff.lowpass_time_constant + dt);
            self.h_int_meas += (m - self.h_int_meas) * a;
        }
    }
}

/// The task-space part of the control action at one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlAction {
    /// tau without the force-feedback term [N m, N], stacked.
    pub tau: ChainVec,
    /// e = [e_1; e_2] (21).
    pub e: Vec12,
    /// Q~_i = Q_id * Q_i^-1 with the tracked signs.
    pub q_err: [Quat; 2],
    /// Signed Q_i.
    pub q: [Quat; 2],
}

impl Controller {
    /// Signed end-effector quaternions in the hemisphere of the state's references.
    pub fn signed_quats(&self, data: &ChainData, state: &ControllerState) -> [Quat; 2] {
        std::array::from_fn(|i| same_hemisphere(data.kin[i].tool.quat(), &state.q_ref[i]))
    }

    /// Errors (21) with the tracked quaternion signs.
    pub fn errors(&self, data: &ChainData, q: &[Quat; 2]) -> (Vec12, [Quat; 2]) {
        let sp = &self.setpoints;
        let (e1, qe1) = ee_error(&sp.p_d[0], &sp.q_d[0], &data.p(0), &q[0]);
        let (e2, qe2) = ee_error(&sp.p_d[1], &sp.q_d[1], &data.p(1), &q[1]);
        (stack(&e1, &e2), [qe1, qe2])
    }

    /// g_e-hat (60) (or g_e of (20) under perfect compensation); zero when disabled.
    pub fn gravity_estimate(&self, model: &ChainModel, data: &ChainData) -> ChainVec {
        match self.gravity_parts(model, data) {
            Some((g, w_pinv_g_o)) => g + data.j_t(&w_pinv_g_o),
            None => ChainVec::zeros(),
        }
    }

    /// The two parts of g_e-hat = g-hat + J^T W^+ g_o-hat (60): g-hat (joint space) and
    /// W^+ g_o-hat (task space, before J^T); `None` when gravity compensation is off.
    fn gravity_parts(&self, model: &ChainModel, data: &ChainData) -> Option<(ChainVec, Vec12)> {
        if !self.gravity.enabled {
            return None;
        }
        let g = if self.gravity.exact {
            model.stack(&data.gravity_torque[0], &data.gravity_torque[1])
        } else {
            model.stack(
                &gravity_torque(
                    &model.arms[0],
                    &data.kin[0],
                    &model.gravity,
                    &self.gravity.link_mass_scale[0],
                ),
                &gravity_torque(
                    &model.arms[1],
                    &data.kin[1],
                    &model.gravity,
                    &self.gravity.link_mass_scale[1],
                ),
            )
        };
        let g_o = vec6(&(-self.gravity.object_mass * model.gravity), &Vec3::zeros());
        Some((g, data.grasp.w_pinv(&g_o)))
    }

    /// The true g_e = g + J^T W^+ g_o.
    pub fn gravity_true(model: &ChainModel, data: &ChainData) -> ChainVec {
        let g = model.stack(&data.gravity_torque[0], &data.gravity_torque[1]);
        let g_o = vec6(&(-model.object.mass * model.gravity), &Vec3::zeros());
        g + data.j_t(&data.grasp.w_pinv(&g_o))
    }

    /// Law (24) (= (20) for Sigma = I) with g_e-hat:
    /// `tau = J^T (W^+ W + V Sigma V^+) K_p e - K_d qd + g_e-hat`.
    /// The force-feedback term `J^T V h_int,c` of (55) is added by the closed-loop
    /// evaluation, which knows h. Written into `out` (the hot path: no copy of the
    /// result).
    pub fn action_into(
        &self,
        model: &ChainModel,
        data: &ChainData,
        qd: &ChainVec,
        state: &ControllerState,
        out: &mut ControlAction,
    ) {
        out.q = self.signed_quats(data, state);
        (out.e, out.q_err) = self.errors(data, &out.q);
        let e = &out.e;
        out.tau = match self.law {
            ControlLaw::ZeroTorque => ChainVec::zeros(),
            ControlLaw::TaskSpace => {
                // One J^T product for both task-space terms:
                // J^T (filtered K_p e + W^+ g_o-hat) - K_d qd + g-hat.
                let u = self.kp.component_mul(e);
                let filtered = data.grasp.filter(&self.sigma, &u);
                match self.gravity_parts(model, data) {
                    Some((g, w_pinv_g_o)) => {
                        data.j_t(&(filtered + w_pinv_g_o)) - self.kd.component_mul(qd) + g
                    }
                    None => data.j_t(&filtered) - self.kd.component_mul(qd),
                }
            }
        };
    }

    /// V_P + V_O of (45)-(46) with the tracked signs.
    pub fn potential(&self, e: &Vec12, q_err: &[Quat; 2]) -> f64 {
        let mut v = 0.0;
        for i in 0..2 {
            for k in 0..3 {
                v += 0.5 * self.kp[6 * i + k] * e[6 * i + k] * e[6 * i + k];
            }
            let kpo = self.kp[6 * i + 3];
            v += kpo * ((1.0 - q_err[i].w).powi(2) + q_err[i].imag().norm_squared());
        }
        v
    }

    /// U_g - U_g-hat of (63): true minus estimated gravitational potential [J].
    pub fn gravity_potential_mismatch(&self, model: &ChainModel, data: &ChainData) -> f64 {
        let ones = [JVec::repeat(1.0); 2];
        let true_u = gravitational_potential(model, data, &ones, model.object.mass);
        let est_u = if self.gravity.enabled {
            gravitational_potential(
                model,
                data,
                &self.gravity.link_mass_scale,
                self.gravity.object_mass,
            )
        } else {
            0.0
        };
        true_u - est_u
    }
}

/// Gravitational potential of both arms (with scaled link masses) and the object [J].
pub fn gravitational_potential(
    model: &ChainModel,
    data: &ChainData,
    link_mass_scale: &[JVec; 2],
    object_mass: f64,
) -> f64 {
    let arms: f64 = (0..2)
        .map(|i| {
            potential_energy(
                &model.arms[i],
                &data.kin[i],
                &model.gravity,
                &link_mass_scale[i],
            )
        })
        .sum();
    arms - object_mass * model.gravity.dot(&data.object.pos)
}
