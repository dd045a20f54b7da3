//! The `Simulation` facade: compiles a v1 scenario into models once (validating
//! everything and naming the offending field), then steps, records and reports progress
//! through an [`Observer`] that can cancel.

use crate::chain::*;
use crate::closed_loop::*;
use crate::control::*;
use crate::equilibrium::predict;
use crate::robot::ArmModel;
use crate::spatial::*;
use crate::taskspace::*;
use coopsim_api::{
    ArmModelSpec, ControlLaw, Drift, EnergyReport, FieldError, FinalState, ForceFeedbackMode,
    Integrator, Prediction, RESULT_FORMAT, Sample, Scenario, SimResult, Summary, ValidationErrors,
};

/// Largest accepted violation of the grasp at t = 0 (m for positions, rad for angles,
/// m/s and rad/s for velocities): reference configurations are printed with 12 digits,
/// while a wrong q0 is off by millimetres.
pub const GRASP_TOLERANCE: f64 = 1e-6;

/// A Jacobian whose smallest/largest singular value ratio is below this at t = 0 is
/// rejected as singular: the controller's analysis assumes J nonsingular.
pub const SINGULARITY_TOLERANCE: f64 = 1e-6;

/// Steps between observer calls: about 0.4 ms of computation, so that a cancellation
/// takes effect well within 100 ms.
const OBSERVE_EVERY: u64 = 32;

/// Receives progress; returning `false` cancels the run.
pub trait Observer {
    fn progress(&mut self, t: f64, duration: f64) -> bool;
}

/// An observer that never cancels.
pub struct NoObserver;

impl Observer for NoObserver {
    fn progress(&mut self, _t: f64, _duration: f64) -> bool {
        true
    }
}

impl<F: FnMut(f64, f64) -> bool> Observer for F {
    fn progress(&mut self, t: f64, duration: f64) -> bool {
        self(t, duration)
    }
}

/// A compiled scenario, ready to run (any number of times, from any thread).
#[derive(Debug, Clone)]
pub struct Simulation {
    pub model: ChainModel,
    pub controller: Controller,
    pub setpoints: CooperativeSetpoints,
    pub x0: State,
    pub dt: f64,
    pub steps: u64,
    pub record_every: u64,
    pub integrator: Integrator,
    pub name: Option<String>,
    pub description: Option<String>,
    /// The paper's prediction (or why it failed), computed at compile time.
    pub prediction: Option<Result<Prediction, String>>,
    /// Warnings found at compile time.
    pub warnings: Vec<String>,
}

fn mat3(m: &[[f64; 3]; 3]) -> Mat3 {
    Mat3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

fn v12(a: &[f64; 6], b: &[f64; 6]) -> Vec12 {
    stack(&Vec6::from_column_slice(a), &Vec6::from_column_slice(b))
}

impl Simulation {
    /// Validates and compiles a scenario.
    pub fn new(s: &Scenario) -> Result<Self, ValidationErrors> {
        s.validate()?;
        let mut warnings = Vec::new();
        let arms = [
            ArmModel::from_spec(&s.arms[0], 0)?,
            ArmModel::from_spec(&s.arms[1], 1)?,
        ];
        for (i, arm) in arms.iter().enumerate() {
            if matches!(s.arms[i].model, ArmModelSpec::Inline(_)) {
                warnings.extend(arm.inertia_warnings());
            }
        }
        let inertia = mat3(&s.object.inertia);
        let inertia = (inertia + inertia.transpose()) * 0.5;
        let inertia_inv = inertia
            .try_inverse()
            .ok_or_else(|| FieldError::new("/object/inertia", "inertia is singular"))?;
        let grasps = [
            frame_from_wire(&s.object.grasps[0]),
            frame_from_wire(&s.object.grasps[1]),
        ];
        let rel = positive_scalar(grasps[0].quat().conjugate() * grasps[1].quat());
        if rel.w < RELATIVE_PI_TOLERANCE {
            return Err(FieldError::new(
                "/object/grasps",
                "the two tool frames are rotated by pi relative to each other: the absolute orientation (eq. 4) is undefined; rotate one tool frame (arms/i/tool) so that the relative rotation is below pi",
            )
            .into());
        }
        let stab = s.sim.stabilization();
        let model = ChainModel {
            arms,
            object: ObjectModel {
                mass: s.object.mass,
                inertia,
                inertia_inv,
            },
            grasps,
            grasps_inv: [grasps[0].inverse(), grasps[1].inverse()],
            gravity: vec3(&s.sim.gravity()),
            stabilization: Stabilization {
                baumgarte_rate: stab.baumgarte_rate,
                projection: stab.projection,
            },
        };
        let k = &s.controller;
        let sp = &s.setpoint;
        let setpoints = CooperativeSetpoints::new(
            vec3(&sp.p_ad),
            quat_from_wire(&sp.q_ad),
            vec3(&sp.p_rd),
            quat_from_wire(&sp.q_rd),
        );
        let kp_arm = Vec6::new(
            k.kp_pos[0],
            k.kp_pos[1],
            k.kp_pos[2],
            k.kp_ori,
            k.kp_ori,
            k.kp_ori,
        );
        let gc = &k.gravity_compensation;
        let scale = gc.link_mass_scale.unwrap_or([1.0; 12]);
        let link_mass_scale = [
            std::array::from_fn(|j| scale[j]),
            std::array::from_fn(|j| scale[6 + j]),
        ];
        let force_feedback = k.force_feedback.as_ref().map(|f| {
            let sensor = f.sensor.clone().unwrap_or(coopsim_api::SensorSpec {
                noise_std: [0.0; 6],
                lowpass_time_constant: 0.0,
                seed: 0,
            });
            ForceFeedback {
                kf: Vec6::from_column_slice(&f.kf),
                h_int_d: Vec6::from_column_slice(&f.h_int_d),
                mode: f.mode,
                noise_std: Vec6::from_column_slice(&sensor.noise_std),
                lowpass_time_constant: sensor.lowpass_time_constant,
                seed: sensor.seed,
            }
        });
        let saturation = if k.torque_saturation {
            let lim: Vec<Vec6> = (0..2)
                .map(|i| {
                    model.arms[i].torque_limits.ok_or_else(|| {
                        FieldError::new(
                            "/controller/torque_saturation",
                            format!(
                                "arm {} has no torque_limits_reference to saturate at",
                                i + 1
                            ),
                        )
                    })
                })
                .collect::<Result<_, _>>()?;
            Some(stack(&lim[0], &lim[1]))
        } else {
            None
        };
        let controller = Controller {
            law: k.law,
            kp: stack(&kp_arm, &kp_arm),
            kd: v12(&k.kd_arm(0), &k.kd_arm(1)),
            sigma: Vec6::from_column_slice(&k.sigma),
            force_feedback,
            gravity: GravityCompensation {
                enabled: gc.enabled,
                object_mass: gc.object_mass,
                link_mass_scale,
                exact: gc.object_mass == s.object.mass && scale.iter().all(|v| *v == 1.0),
            },
            setpoints: setpoints.end_effectors(),
            branch: s.sim.quaternion_branch,
            saturation,
        };
        if k.law == ControlLaw::TaskSpace && k.kd.contains(&0.0) {
            warnings.push("some K_d entries are zero: the regulator is not guaranteed to converge (K_d must be positive definite)".into());
        }
        if let Some(ff) = &controller.force_feedback
            && ff.mode == ForceFeedbackMode::Sampled
        {
            let mult = ff.sampled_multipliers(s.sim.dt);
            let bad: Vec<String> = (0..6)
                .filter(|&i| mult[i].abs() >= 1.0)
                .map(|i| {
                    format!(
                        "component {i}: K_f = {}, multiplier {:.3}",
                        ff.kf[i], mult[i]
                    )
                })
                .collect();
            if !bad.is_empty() {
                warnings.push(format!(
                    "the sampled internal-force loop is unstable ({}): its per-period multiplier 1 - a (1 + K_f) must lie in (-1, 1); without low-pass (a = 1) every eigenvalue of K_f must be below 1",
                    bad.join("; ")
                ));
            }
        }
        let x0 = State {
            q: v12(&s.arms[0].q0, &s.arms[1].q0),
            qd: v12(&s.arms[0].qd0, &s.arms[1].qd0),
            energy: nalgebra::Vector3::zeros(),
        };
        // Geometric checks at t = 0.
        let mut data = ChainData::default();
        update_positions(&model, &x0.q, &mut data);
        update_dynamics(&model, &x0.qd, &mut data);
        for i in 0..2 {
            let sv = data.kin[i].jacobian.singular_values();
            let ratio = sv.min() / sv.max();
            if ratio < SINGULARITY_TOLERANCE {
                return Err(FieldError::new(
                    format!("/arms/{i}/q0"),
                    format!(
                        "the Jacobian of arm {} is singular at the start (smallest/largest singular value = {ratio:.2e} < {SINGULARITY_TOLERANCE:e})",
                        i + 1
                    ),
                )
                .into());
            }
        }
        let (dp, dr) = (lin(&data.drift).norm(), ang(&data.drift).norm());
        if dp > GRASP_TOLERANCE || dr > GRASP_TOLERANCE {
            return Err(FieldError::new(
                "/arms/1/q0",
                format!(
                    "the initial configuration violates the grasp: with arm 1 at its q0, tool 2 is {dp:.3e} m and {dr:.3e} rad away from where the grasps put it (tolerance {GRASP_TOLERANCE:e})"
                ),
            )
            .into());
        }
        let (vp, vr) = (lin(&data.drift_rate).norm(), ang(&data.drift_rate).norm());
        if vp > GRASP_TOLERANCE || vr > GRASP_TOLERANCE {
            return Err(FieldError::new(
                "/arms/1/qd0",
                format!(
                    "the initial velocities violate the grasp: tool 2 moves {vp:.3e} m/s and {vr:.3e} rad/s relative to the object carried by arm 1"
                ),
            )
            .into());
        }
        cooperative(
            &data.p(0),
            &data.kin[0].tool.quat(),
            &data.p(1),
            &data.kin[1].tool.quat(),
        )
        .map_err(|e| FieldError::new("/object/grasps", e.to_string()))?;
        let prediction = predict(&model, &controller, &setpoints, &x0.q);
        if let Some(Err(why)) = &prediction {
            warnings.push(format!("no prediction: {why}"));
        }
        Ok(Self {
            model,
            controller,
            setpoints,
            x0,
            dt: s.sim.dt,
            steps: s.sim.steps(),
            record_every: s.sim.record_every(),
            integrator: s.sim.integrator,
            name: s.name.clone(),
            description: s.description.clone(),
            prediction,
            warnings,
        })
    }

    /// Simulated duration [s].
    pub fn duration(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Initial controller state (quaternion signs chosen by the branch).
    pub fn initial_controller_state(&self, data: &mut ChainData) -> ControllerState {
        update_positions(&self.model, &self.x0.q, data);
        ControllerState::new(&self.controller, data)
    }

    /// Advances `x` by one step; `eval` is the evaluation at `x` (its k1).
    pub fn step(
        &self,
        x: &State,
        eval: &Evaluation,
        cstate: &ControllerState,
        t: f64,
        data: &mut ChainData,
    ) -> Result<State, SimError> {
        let mut next = integrate_step(self.integrator, x, &eval.derivative, self.dt, |xs| {
            evaluate(&self.model, &self.controller, cstate, xs, t, data).map(|e| e.derivative)
        })?;
        if self.model.stabilization.projection {
            project(&self.model, &mut next.q, &mut next.qd, data);
        }
        Ok(next)
    }

    /// Evaluates at `x` and then makes the controller state follow it: the quaternion
    /// sign references become the signed Q_i at `x` (the reference for all stages of the
    /// step from `x`), and the sampled force loop measures.
    pub fn evaluate_at(
        &self,
        x: &State,
        cstate: &mut ControllerState,
        t: f64,
        data: &mut ChainData,
    ) -> Result<Evaluation, SimError> {
        let eval = evaluate(&self.model, &self.controller, cstate, x, t, data)?;
        cstate.q_ref = eval.action.q;
        Ok(eval)
    }

    /// Runs the whole scenario.
    pub fn run(&self, observer: &mut dyn Observer) -> Result<SimResult, SimError> {
        let clock = crate::clock::Clock::start();
        let mut data = ChainData::default();
        let mut cstate = self.initial_controller_state(&mut data);
        let mut x = self.x0;
        let sampled = self
            .controller
            .force_feedback
            .filter(|f| f.mode == ForceFeedbackMode::Sampled);
        if let Some(ff) = &sampled {
            // The sensor reads once before the loop closes (no feedback term yet).
            let mut probe = self.clone();
            probe.controller.force_feedback = None;
            let e0 = evaluate(&probe.model, &probe.controller, &cstate, &x, 0.0, &mut data)?;
            cstate.measure(ff, &e0.h_int, self.dt, true);
        }
        let duration = self.duration();
        let mut series = Vec::with_capacity((self.steps / self.record_every + 2) as usize);
        let mut max_drift = Drift::default();
        let mut max_tau = [0.0f64; 12];
        let mut saturated_steps = 0u64;
        let mut max_v_increase = 0.0f64;
        let mut last_v: Option<f64> = None;
        let mut energy0 = None;
        let mut lyap0 = 0.0;
        let mut n = 0u64;
        loop {
            let t = n as f64 * self.dt;
            let eval = self.evaluate_at(&x, &mut cstate, t, &mut data)?;
            let drift = Drift {
                position: lin(&data.drift).norm(),
                orientation: ang(&data.drift).norm(),
            };
            max_drift.position = max_drift.position.max(drift.position);
            max_drift.orientation = max_drift.orientation.max(drift.orientation);
            for k in 0..12 {
                max_tau[k] = max_tau[k].max(eval.tau[k].abs());
            }
            if eval.saturated {
                saturated_steps += 1;
            }
            let last = n == self.steps;
            if n.is_multiple_of(self.record_every) || last {
                let sample = self.sample(t, &x, &eval, &data, drift)?;
                if let Some(prev) = last_v {
                    max_v_increase = max_v_increase.max(sample.lyapunov - prev);
                } else {
                    lyap0 = sample.lyapunov;
                    energy0 = Some(self.total_energy(&x, &data));
                }
                last_v = Some(sample.lyapunov);
                series.push(sample);
            }
            if last {
                let final_state = self.final_state(t, &x, &eval, &data)?;
                let energy = EnergyReport {
                    initial_total: energy0.unwrap_or(0.0),
                    final_total: self.total_energy(&x, &data),
                    actuator_work: x.energy[0],
                    damping_dissipated: x.energy[1],
                    friction_dissipated: x.energy[2],
                    lyapunov_initial: lyap0,
                };
                let mut warnings = self.warnings.clone();
                if saturated_steps > 0 {
                    warnings.push(format!(
                        "joint torques were saturated at the torque limits during {saturated_steps} steps ({:.3} s)",
                        saturated_steps as f64 * self.dt
                    ));
                } else if self.controller.saturation.is_none() {
                    let over: Vec<String> = (0..12)
                        .filter_map(|k| {
                            let lim = self.model.arms[k / 6].torque_limits?[k % 6];
                            (max_tau[k] > lim).then(|| {
                                format!(
                                    "arm {} joint {}: {:.2} > {:.1}",
                                    k / 6 + 1,
                                    k % 6 + 1,
                                    max_tau[k],
                                    lim
                                )
                            })
                        })
                        .collect();
                    if !over.is_empty() {
                        warnings.push(format!(
                            "max |tau| exceeds the reference torque limits [N m] ({}); set controller.torque_saturation to clamp",
                            over.join("; ")
                        ));
                    }
                }
                observer.progress(duration, duration);
                return Ok(SimResult {
                    format: RESULT_FORMAT.to_string(),
                    name: self.name.clone(),
                    description: self.description.clone(),
                    summary: Summary {
                        final_state,
                        prediction: self.prediction.clone().and_then(|p| p.ok()),
                        max_lyapunov_increase: max_v_increase,
                        max_constraint_drift: max_drift,
                        max_abs_torque: max_tau,
                        wall_time_s: clock.elapsed_s(),
                        steps: self.steps,
                        energy,
                        saturated_steps,
                    },
                    series,
                    warnings,
                });
            }
            if n.is_multiple_of(OBSERVE_EVERY) && !observer.progress(t, duration) {
                return Err(SimError::Cancelled { t });
            }
            let next = self.step(&x, &eval, &cstate, t, &mut data)?;
            if let Some(ff) = &sampled {
                cstate.measure(ff, &eval.h_int, self.dt, false);
            }
            if !next.q.iter().chain(next.qd.iter()).all(|v| v.is_finite()) {
                return Err(SimError::Diverged {
                    t: t + self.dt,
                    what: "non-finite joint state".into(),
                });
            }
            x = next;
            n += 1;
        }
    }

    /// Kinetic energy of arms and object [J]: `1/2 qd^T M qd + 1/2 v_o^T M_o v_o`, which is
    /// `1/2 v^T M_e v` of (44) under the constraint (no J inverse needed).
    pub fn kinetic_energy(&self, x: &State, data: &ChainData) -> f64 {
        let [a, b] = halves(&x.qd);
        let arms = 0.5 * (a.dot(&(data.mass[0] * a)) + b.dot(&(data.mass[1] * b)));
        let obj = &self.model.object;
        let r = data.object.rot;
        let w = ang(&data.v_o);
        let obj_ke = 0.5 * obj.mass * lin(&data.v_o).norm_squared()
            + 0.5 * w.dot(&(r * obj.inertia * r.transpose() * w));
        arms + obj_ke
    }

    /// Kinetic plus gravitational potential energy (relative to z = 0) [J].
    pub fn total_energy(&self, x: &State, data: &ChainData) -> f64 {
        self.kinetic_energy(x, data)
            + gravitational_potential(&self.model, data, &[[1.0; 6]; 2], self.model.object.mass)
    }

    /// Lyapunov function V (44), plus U_g - U_g-hat (63) under imperfect compensation [J].
    pub fn lyapunov(&self, x: &State, eval: &Evaluation, data: &ChainData) -> f64 {
        self.kinetic_energy(x, data)
            + self
                .controller
                .potential(&eval.action.e, &eval.action.q_err)
            + self
                .controller
                .gravity_potential_mismatch(&self.model, data)
    }

    fn cooperative_errors(&self, data: &ChainData) -> Result<(Vec3, f64, Vec3, f64), SimError> {
        let c = cooperative(
            &data.p(0),
            &data.kin[0].tool.quat(),
            &data.p(1),
            &data.kin[1].tool.quat(),
        )
        .map_err(|e| SimError::Diverged {
            t: f64::NAN,
            what: e.to_string(),
        })?;
        let sp = &self.setpoints;
        Ok((
            sp.p_ad - c.p_a,
            abs_ori_err_angle(&sp.q_ad, &c.q_a),
            sp.p_rd - c.p_r,
            rel_ori_err_angle(&c.q_r, &sp.q_rd),
        ))
    }

    fn sample(
        &self,
        t: f64,
        x: &State,
        eval: &Evaluation,
        data: &ChainData,
        drift: Drift,
    ) -> Result<Sample, SimError> {
        let (ap, ao, rp, ro) = self.cooperative_errors(data)?;
        let q_o = data.object.quat();
        Ok(Sample {
            t,
            q: x.q.into(),
            h_int: eval.h_int.into(),
            h_ext: data.grasp.w(&eval.accel.h).into(),
            abs_pos_err_norm: ap.norm(),
            abs_ori_err_angle: ao,
            rel_pos_err_norm: rp.norm(),
            rel_ori_err_angle: ro,
            lyapunov: self.lyapunov(x, eval, data),
            constraint_drift: drift,
            tau: eval.tau.into(),
            object_position: data.object.pos.into(),
            object_orientation: [q_o.w, q_o.i, q_o.j, q_o.k],
        })
    }

    fn final_state(
        &self,
        t: f64,
        x: &State,
        eval: &Evaluation,
        data: &ChainData,
    ) -> Result<FinalState, SimError> {
        let (ap, ao, rp, ro) = self.cooperative_errors(data)?;
        let e = &eval.action.e;
        Ok(FinalState {
            t,
            q: x.q.into(),
            qd: x.qd.into(),
            ee_errors: std::array::from_fn(|i| std::array::from_fn(|k| e[6 * i + k])),
            abs_pos_err: ap.into(),
            abs_ori_err_angle: ao,
            rel_pos_err: rp.into(),
            rel_ori_err_angle: ro,
            h: eval.accel.h.into(),
            h_int: eval.h_int.into(),
            h_ext: data.grasp.w(&eval.accel.h).into(),
            lyapunov: self.lyapunov(x, eval, data),
            tau: eval.tau.into(),
        })
    }
}

/// Parses, compiles and runs a scenario given as JSON text.
pub fn run_json(json: &str, observer: &mut dyn Observer) -> Result<SimResult, RunError> {
    let scenario = coopsim_api::parse_scenario(json).map_err(RunError::Invalid)?;
    let sim = Simulation::new(&scenario).map_err(RunError::Invalid)?;
    sim.run(observer).map_err(RunError::Simulation)
}

/// Either bad input or a failed simulation.
#[derive(Debug, Clone, PartialEq)]
pub enum RunError {
    Invalid(ValidationErrors),
    Simulation(SimError),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Invalid(e) => write!(f, "invalid scenario:\n{e}"),
            RunError::Simulation(e) => write!(f, "simulation failed: {e}"),
        }
    }
}

impl std::error::Error for RunError {}
