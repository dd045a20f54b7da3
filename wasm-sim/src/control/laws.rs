//! The paper's regulators: PD + gravity compensation (20), kinetostatic filtering (24),
//! internal-force feedback (55)-(56), imperfect gravity compensation (60), and a
//! zero-torque law for passive tests.

use crate::control::controller::{ControlContext, Controller, LawError};
use crate::control::taskspace::{EndEffectorSetpoints, ee_error_quat};
use crate::dynamics::arm::{gravity_torque_into, potential_energy};
use crate::dynamics::chain::{ChainAccel, ChainData, ChainModel};
use crate::dynamics::spatial::*;
use crate::sim::rng::Rng;
use coopsim_api::{ControlLaw, ForceFeedbackMode, QuaternionBranch};
use nalgebra::Quaternion;

/// Internal-force feedback (55)-(56).
///
/// Over the scalar `T` ([`Real`]): one run's gains, or one run's per lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceFeedback<T = f64> {
    /// Diagonal of K_f.
    pub kf: Vec6<T>,
    /// h_int,d [N, N m].
    pub h_int_d: Vec6<T>,
    pub mode: ForceFeedbackMode,
    /// Sensor noise standard deviations (sampled mode) [N, N m].
    pub noise_std: Vec6<T>,
    /// Low-pass time constant (sampled mode) [s]; 0 = none.
    pub lowpass_time_constant: T,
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
pub struct GravityCompensation<T = f64> {
    pub enabled: bool,
    /// Estimated object mass [kg].
    pub object_mass: T,
    /// Body-mass factors of the controller's arm models (per arm, n_i used).
    pub link_mass_scale: [JVec<T>; 2],
    /// True when the estimate equals the true model (perfect compensation).
    pub exact: bool,
}

/// The immutable controller.
///
/// Over the scalar `T` ([`Real`]): one run's controller, or one per lane of a batch
/// ([`TaskSpaceLaw::gather`]); the law's structure (law, gravity compensation on or off,
/// the force loop's mode, saturation on or off) is the same in every lane.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskSpaceLaw<T: Real = f64> {
    pub law: ControlLaw,
    /// Diagonal of K_p = diag(K_pP, k_pO I, K_pP, k_pO I) (task space).
    pub kp: Vec12<T>,
    /// Diagonal of K_d (joint space, stacked n_1 + n_2).
    pub kd: ChainVec<T>,
    /// Diagonal of Sigma.
    pub sigma: Vec6<T>,
    pub force_feedback: Option<ForceFeedback<T>>,
    pub gravity: GravityCompensation<T>,
    pub setpoints: EndEffectorSetpoints<T>,
    pub branch: QuaternionBranch,
    /// Torque limits when saturation is on (stacked).
    pub saturation: Option<ChainVec<T>>,
}

/// The controller's state: quaternion signs, sampled force measurement, noise generator
/// (one per lane: `rng[k]` is lane k's; one run uses `rng[0]`).
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerState<T: Real = f64> {
    /// Sign references of Q_1, Q_2: each evaluation flips Q_i into their hemisphere.
    pub q_ref: [Quaternion<T>; 2],
    /// Filtered h_int measurement of the previous control period (sampled mode).
    pub h_int_meas: Vec6<T>,
    pub rng: [Rng; MAX_LANES],
}

impl ControllerState {
    /// Chooses the initial signs of Q_i from the branch (SPEC §6): `eta~_i >= 0`
    /// ("shortest") or `<= 0` ("antipodal"), with `eta~_i = Q_id . Q_i`.
    pub fn new(ctrl: &TaskSpaceLaw, data: &ChainData) -> Self {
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
            rng: std::array::from_fn(|_| Rng::new(seed)),
        }
    }
}

impl<T: Real> ControllerState<T> {
    /// The batch state whose lane `k` is `states[k]` (`states.len() == T::LANES`).
    pub fn gather(states: &[&ControllerState]) -> Self {
        Self {
            q_ref: std::array::from_fn(|i| quat_gather(|k| states[k].q_ref[i])),
            h_int_meas: T::gather(|k| states[k].h_int_meas),
            rng: std::array::from_fn(|k| {
                states
                    .get(k)
                    .map_or_else(|| Rng::new(0), |s| s.rng[0].clone())
            }),
        }
    }

    /// Lane `k` as one run's state.
    pub fn lane(&self, k: usize) -> ControllerState {
        let rng = self.rng[k].clone();
        ControllerState {
            q_ref: self.q_ref.map(|q| quat_lane(&q, k)),
            h_int_meas: lane_of(&self.h_int_meas, k),
            rng: std::array::from_fn(|_| rng.clone()),
        }
    }

    /// Records a new force measurement (sampled mode): noise, then first-order low-pass.
    pub fn measure(&mut self, ff: &ForceFeedback<T>, h_int: &Vec6<T>, dt: f64, first: bool) {
        let mut m = *h_int;
        for k in 0..6 {
            // Lane by lane: each lane draws from its own generator, only where its
            // noise is on.
            m[k] = T::from_lanes(|l| {
                let (x, std) = (m[k].lane(l), ff.noise_std[k].lane(l));
                if std > 0.0 {
                    x + std * self.rng[l].normal()
                } else {
                    x
                }
            });
        }
        if first {
            self.h_int_meas = m;
        } else {
            let dt = T::splat(dt);
            let a = dt / (ff.lowpass_time_constant + dt);
            self.h_int_meas += (m - self.h_int_meas) * a;
        }
    }
}

/// The task-space quantities of the scenario's set-points at one state, measured before
/// any law runs (every law sees them, [`crate::control::controller::ControlContext`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlAction<T: Real = f64> {
    /// e = [e_1; e_2] (21).
    pub e: Vec12<T>,
    /// Q~_i = Q_id * Q_i^-1 with the tracked signs.
    pub q_err: [Quaternion<T>; 2],
    /// Signed Q_i.
    pub q: [Quaternion<T>; 2],
}

impl<T: Real> Default for ControlAction<T> {
    fn default() -> Self {
        let zero = Quaternion::from(nalgebra::Vector4::<T>::zeroed());
        Self {
            e: Vec12::zeroed(),
            q_err: [zero; 2],
            q: [zero; 2],
        }
    }
}

impl<T: Real> ControlAction<T> {
    /// Lane `k`.
    pub fn lane(&self, k: usize) -> ControlAction {
        ControlAction {
            e: lane_of(&self.e, k),
            q_err: self.q_err.map(|q| quat_lane(&q, k)),
            q: self.q.map(|q| quat_lane(&q, k)),
        }
    }
}

/// Why controllers cannot share a batch: their laws differ in structure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DifferentLaws;

impl<T: Real> TaskSpaceLaw<T> {
    /// The batch controller whose lane `k` is `ctrls[k]` (`ctrls.len() == T::LANES`), if
    /// their laws have the same structure (law, branch, gravity compensation on or off,
    /// force loop and its mode, saturation on or off).
    pub fn gather(ctrls: &[&TaskSpaceLaw]) -> Result<Self, DifferentLaws> {
        let c0 = ctrls.first().ok_or(DifferentLaws)?;
        let same = ctrls.len() == T::LANES
            && ctrls.iter().all(|c| {
                c.law == c0.law
                    && c.branch == c0.branch
                    && c.gravity.enabled == c0.gravity.enabled
                    && c.force_feedback.map(|f| f.mode) == c0.force_feedback.map(|f| f.mode)
                    && c.saturation.is_some() == c0.saturation.is_some()
            });
        if !same {
            return Err(DifferentLaws);
        }
        let force_feedback = c0.force_feedback.map(|f0| {
            let ff = |k: usize| ctrls[k].force_feedback.unwrap_or(f0);
            ForceFeedback {
                kf: T::gather(|k| ff(k).kf),
                h_int_d: T::gather(|k| ff(k).h_int_d),
                mode: f0.mode,
                noise_std: T::gather(|k| ff(k).noise_std),
                lowpass_time_constant: T::from_lanes(|k| ff(k).lowpass_time_constant),
                seed: f0.seed,
            }
        });
        Ok(Self {
            law: c0.law,
            kp: T::gather(|k| ctrls[k].kp),
            kd: T::gather(|k| ctrls[k].kd),
            sigma: T::gather(|k| ctrls[k].sigma),
            force_feedback,
            gravity: GravityCompensation {
                enabled: c0.gravity.enabled,
                object_mass: T::from_lanes(|k| ctrls[k].gravity.object_mass),
                link_mass_scale: std::array::from_fn(|i| {
                    T::gather(|k| ctrls[k].gravity.link_mass_scale[i])
                }),
                // The computed g-hat is the true g's bits where a lane's estimate is exact.
                exact: ctrls.iter().all(|c| c.gravity.exact),
            },
            setpoints: EndEffectorSetpoints {
                p_d: std::array::from_fn(|i| T::gather(|k| ctrls[k].setpoints.p_d[i])),
                q_d: std::array::from_fn(|i| quat_gather(|k| ctrls[k].setpoints.q_d[i])),
            },
            branch: c0.branch,
            saturation: c0
                .saturation
                .map(|s0| T::gather(|k| ctrls[k].saturation.unwrap_or(s0))),
        })
    }

    /// Signed end-effector quaternions in the hemisphere of the state's references
    /// (per lane: the sign is a per-lane decision, a mask).
    pub fn signed_quats(
        &self,
        data: &ChainData<T>,
        state: &ControllerState<T>,
    ) -> [Quaternion<T>; 2] {
        // Called directly, not through `std::array::from_fn` (its closure calls were not
        // inlined for lanes).
        let signed = |i: usize| lane_quat::same_hemisphere(&data.tool_quat[i], &state.q_ref[i]);
        [signed(0), signed(1)]
    }

    /// Errors (21) with the tracked quaternion signs.
    pub fn errors(
        &self,
        data: &ChainData<T>,
        q: &[Quaternion<T>; 2],
    ) -> (Vec12<T>, [Quaternion<T>; 2]) {
        let sp = &self.setpoints;
        let q_err = [
            ee_error_quat(&sp.q_d[0], &q[0]),
            ee_error_quat(&sp.q_d[1], &q[1]),
        ];
        // The vector part (nalgebra stores a quaternion's coordinates as [i, j, k, w]).
        let imag = |q: &Quaternion<T>| Vec3::new(q.coords[0], q.coords[1], q.coords[2]);
        let e = |i: usize| vec6(&(sp.p_d[i] - data.p(i)), &imag(&q_err[i]));
        (stack(&e(0), &e(1)), q_err)
    }

    /// g_e-hat (60) (or g_e of (20) under perfect compensation); zero when disabled.
    pub fn gravity_estimate(&self, model: &ChainModel, data: &ChainData<T>) -> ChainVec<T> {
        match self.object_gravity(model, data) {
            Some(w_pinv_g_o) => {
                // J^T W^+ g_o-hat + g-hat: the bits of g-hat + J^T W^+ g_o-hat (a sum of
                // two terms does not depend on their order).
                let mut g = data.j_t(&w_pinv_g_o);
                self.add_joint_gravity(model, data, &mut g);
                g
            }
            None => ChainVec::zeroed(),
        }
    }

    /// The task-space part of g_e-hat = g-hat + J^T W^+ g_o-hat (60): W^+ g_o-hat (before
    /// J^T); `None` when gravity compensation is off.
    #[inline(always)]
    fn object_gravity(&self, model: &ChainModel, data: &ChainData<T>) -> Option<Vec12<T>> {
        if !self.gravity.enabled {
            return None;
        }
        let g_o = vec6(
            &(T::lift(&model.gravity) * (-self.gravity.object_mass)),
            &Vec3::zeroed(),
        );
        Some(data.grasp.w_pinv(&g_o))
    }

    /// Adds the joint-space part of g_e-hat (60), each arm's g-hat, to its rows of `tau`
    /// (when gravity compensation is on). In place: built as a vector of the chain and
    /// added, it was zeroed, filled and copied at each evaluation.
    #[inline(always)]
    fn add_joint_gravity(&self, model: &ChainModel, data: &ChainData<T>, tau: &mut ChainVec<T>) {
        if !self.gravity.enabled {
            return;
        }
        for i in 0..2 {
            let (arm, rows) = (&model.arms[i], arm_view_mut(tau, model.offset(i)));
            // Each branch with its own loop: one loop over a slice chosen by the branch
            // took 0.6 % more instructions in a four-lane sweep (measured).
            let n = arm.n.min(MAX_JOINTS);
            if self.gravity.exact {
                let g = &data.gravity_torque[i];
                for j in 0..n {
                    rows[j] += g[j];
                }
            } else {
                let mut g = [T::zero(); MAX_JOINTS];
                let scale = &self.gravity.link_mass_scale[i];
                gravity_torque_into(arm, &data.kin[i], &model.gravity, scale, &mut g);
                for j in 0..n {
                    rows[j] += g[j];
                }
            }
        }
    }

    /// The task-space quantities at the state in `data`: the signed Q_i (in the
    /// hemisphere of the state's references) and the errors (21), written into `out`.
    pub fn measure_into(
        &self,
        data: &ChainData<T>,
        state: &ControllerState<T>,
        out: &mut ControlAction<T>,
    ) {
        out.q = self.signed_quats(data, state);
        (out.e, out.q_err) = self.errors(data, &out.q);
    }

    /// Law (24) (= (20) for Sigma = I) with g_e-hat, without the force loop:
    /// `tau = J^T (W^+ W + V Sigma V^+) K_p e - K_d qd + g_e-hat`, written into `tau`
    /// (the hot path: no copy of the result).
    pub fn task_space_torques_into(
        &self,
        model: &ChainModel,
        data: &ChainData<T>,
        qd: &ChainVec<T>,
        action: &ControlAction<T>,
        tau: &mut ChainVec<T>,
    ) {
        let e = &action.e;
        match self.law {
            ControlLaw::ZeroTorque => *tau = ChainVec::zeroed(),
            ControlLaw::TaskSpace => {
                // One J^T product for both task-space terms:
                // J^T (filtered K_p e + W^+ g_o-hat) - K_d qd + g-hat, in place in `tau`.
                let u = self.kp.component_mul(e);
                let filtered = data.grasp.filter(&self.sigma, &u);
                // `(tau - K_d qd) + g-hat`, in place entry by entry over `chain_entries`
                // (past the chain's entries `j_t_into` wrote zeros and `K_d qd` is zero).
                // nalgebra's `tau -= K_d.component_mul(qd)` built the product in a stack
                // temporary: for lanes, 640 bytes of all MAX_CHAIN_DOFS entries.
                let n = chain_entries::<T>(model.dofs());
                match self.object_gravity(model, data) {
                    Some(w_pinv_g_o) => data.j_t_into(&(filtered + w_pinv_g_o), tau),
                    None => data.j_t_into(&filtered, tau),
                }
                for i in 0..n {
                    tau[i] -= self.kd[i] * qd[i];
                }
                self.add_joint_gravity(model, data, tau);
            }
        }
    }

    /// The whole law (24) + (55)-(56) at the context's state: the task-space torques,
    /// then the force-feedback term `J^T V h_int,c` of (55) (it needs h, so the chain is
    /// solved for the torques so far, into `scratch`).
    #[inline(always)]
    pub fn torques_into(
        &self,
        ctx: &ControlContext<'_, T>,
        scratch: &mut ChainAccel<T>,
        tau: &mut ChainVec<T>,
    ) {
        let (model, data) = (ctx.model, ctx.data);
        self.task_space_torques_into(model, data, ctx.qd, ctx.action, tau);
        if let Some(ff) = &self.force_feedback {
            // h_int,c (56) with h_int the current (algebraic) or last sampled measurement.
            let h_c = match ff.mode {
                ForceFeedbackMode::Algebraic => {
                    // h is affine in tau and J^T V x shifts h by exactly V x (W V = 0,
                    // V^+ V = I), so the loop h_int = h_int0 + h_int,c(h_int) has the exact
                    // solution h_int = h_int,d + (I + K_f)^-1 h_int0; then h_int,c follows
                    // from (56).
                    data.kkt.solve_into(data, tau, scratch);
                    let h_int0 = data.grasp.v_pinv(&scratch.h);
                    let h_int = ff.h_int_d + h_int0.component_div(&ff.kf.add_scalar(T::one()));
                    ff.h_int_d + ff.kf.component_mul(&(ff.h_int_d - h_int))
                }
                ForceFeedbackMode::Sampled => {
                    ff.h_int_d + ff.kf.component_mul(&(ff.h_int_d - ctx.cstate.h_int_meas))
                }
            };
            *tau += data.j_t(&data.grasp.v(&h_c));
        }
    }
}

impl<T: Real> TaskSpaceLaw<T> {
    /// K_d when the law applies it (the zero-torque law applies none, so its energy
    /// report dissipates nothing by damping).
    fn joint_damping(&self) -> Option<&ChainVec<T>> {
        match self.law {
            ControlLaw::TaskSpace => Some(&self.kd),
            ControlLaw::ZeroTorque => None,
        }
    }
}

/// The paper's laws through the one [`Controller`] interface.
impl<T: Real> Controller<T> for TaskSpaceLaw<T> {
    #[inline(always)]
    fn torques(
        &mut self,
        ctx: &ControlContext<'_, T>,
        scratch: &mut ChainAccel<T>,
        tau: &mut ChainVec<T>,
    ) -> Result<(), LawError> {
        self.torques_into(ctx, scratch, tau);
        Ok(())
    }

    fn damping(&self) -> Option<&ChainVec<T>> {
        self.joint_damping()
    }
}

/// The scenario's own law, borrowed (a [`crate::Simulation`] runs it without a copy).
impl<T: Real> Controller<T> for &TaskSpaceLaw<T> {
    #[inline(always)]
    fn torques(
        &mut self,
        ctx: &ControlContext<'_, T>,
        scratch: &mut ChainAccel<T>,
        tau: &mut ChainVec<T>,
    ) -> Result<(), LawError> {
        self.torques_into(ctx, scratch, tau);
        Ok(())
    }

    fn damping(&self) -> Option<&ChainVec<T>> {
        self.joint_damping()
    }
}

impl TaskSpaceLaw {
    /// The true g_e = g + J^T W^+ g_o.
    pub fn gravity_true(model: &ChainModel, data: &ChainData) -> ChainVec {
        let g = model.stack(&data.gravity_torque[0], &data.gravity_torque[1]);
        let g_o = vec6(&(-model.object.mass * model.gravity), &Vec3::zeros());
        g + data.j_t(&data.grasp.w_pinv(&g_o))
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
