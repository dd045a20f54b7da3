//! The compile step: a v1 scenario becomes a [`Simulation`] once, every field validated
//! and every error naming its field (a JSON pointer). Arm models are built (DH, URDF or
//! built-in), per-arm vectors are checked against each arm's number of joints, the
//! initial configuration is taken from `q0` or solved by inverse kinematics from
//! `object.pose0`, and the start is checked (grasp closure, singular Jacobians, singular
//! mass matrices) before the paper's prediction is computed.

use crate::analysis::equilibrium::predict;
use crate::control::laws::{ForceFeedback, GravityCompensation, TaskSpaceLaw};
use crate::control::taskspace::{CooperativeSetpoints, RELATIVE_PI_TOLERANCE, cooperative};
use crate::dynamics::chain::*;
use crate::dynamics::cholesky::Cholesky;
use crate::dynamics::spatial::*;
use crate::model::builtin::{self, BuiltinUrdf};
use crate::model::urdf::{ChainSpec, UrdfRobot};
use crate::model::{ArmModel, dh, ik};
use crate::sim::closed_loop::State;
use crate::sim::simulation::Simulation;
use coopsim_api::{
    ArmModelSpec, ArmReport, ArmSpec, ControlLaw, FieldError, ForceFeedbackMode, Scenario,
    UrdfModelSpec, ValidationErrors,
};
use std::collections::BTreeMap;

/// Largest accepted violation of the grasp at t = 0 (m for positions, rad for angles,
/// m/s and rad/s for velocities): reference configurations are printed with 12 digits,
/// while a wrong q0 is off by millimetres.
pub const GRASP_TOLERANCE: f64 = 1e-6;

/// A start whose scaled Jacobian ([`ik::singularity_measure`]) has a singular-value ratio
/// below this is rejected as singular: the controller's analysis assumes J of full rank.
pub const SINGULARITY_TOLERANCE: f64 = 1e-6;

/// One arm as built from its spec, before the closed chain is assembled.
struct BuiltArm {
    model: ArmModel,
    /// The URDF damping (default friction), zeros for DH robots.
    damping: JVec,
    /// Where the inverse kinematics starts when the scenario gives no seed.
    ready: JVec,
    /// The name reported in the result.
    label: String,
    warnings: Vec<String>,
}

fn err(field: impl Into<String>, problem: impl Into<String>) -> ValidationErrors {
    ValidationErrors::one(FieldError::new(field, problem))
}

/// A URDF chain: from the user's document or a built-in robot's, with the built-in's
/// defaults for what the user leaves out.
fn urdf_arm(
    u: &UrdfModelSpec,
    builtin: Option<BuiltinUrdf>,
    base: Frame,
    tool: Frame,
    field: &str,
) -> Result<BuiltArm, ValidationErrors> {
    if u.urdf_file.is_some() {
        return Err(err(
            format!("{field}/urdf_file"),
            "urdf_file names a file, and only the command line (`coopsim run`) reads files: give the URDF document itself as \"urdf\"",
        ));
    }
    let parsed;
    let (robot, key) = match (&u.urdf, builtin) {
        (Some(text), _) => {
            parsed = UrdfRobot::parse(text).map_err(|m| err(format!("{field}/urdf"), m))?;
            (&parsed, "urdf")
        }
        (None, Some(b)) => (b.robot(), "builtin"),
        (None, None) => return Err(err(field, "no URDF document (\"urdf\") given")),
    };
    let mut locked: BTreeMap<String, f64> = BTreeMap::new();
    if let Some(b) = builtin
        && u.urdf.is_none()
    {
        locked.extend(b.locked_joints.iter().map(|(k, v)| (k.to_string(), *v)));
    }
    if let Some(user) = &u.locked_joints {
        locked.extend(user.iter().map(|(k, v)| (k.clone(), *v)));
    }
    let defaults = builtin.filter(|_| u.urdf.is_none());
    let tip = match (&u.tip_link, defaults) {
        (Some(t), _) => t.as_str(),
        (None, Some(b)) => b.tip_link,
        (None, None) => {
            return Err(err(
                format!("{field}/tip_link"),
                "name the last link of the chain (the tool frame is given in it)",
            ));
        }
    };
    let base_link = u.base_link.as_deref().or(defaults.map(|b| b.base_link));
    let spec = ChainSpec {
        base_link,
        tip_link: tip,
        locked_joints: &locked,
    };
    let arm = robot
        .chain(&spec, base, tool)
        .map_err(|e| ValidationErrors::one(e.at(field, key)))?;
    let plain_builtin = defaults.is_some() && u.is_plain_builtin();
    let ready = match defaults {
        Some(b) if b.ready.len() == arm.model.n && plain_builtin => jvec(b.ready),
        _ => ik::mid_range(&arm.model),
    };
    let label = match defaults {
        Some(b) => b.name.to_string(),
        None => robot.name.clone(),
    };
    Ok(BuiltArm {
        damping: arm.damping,
        ready,
        label,
        warnings: arm.warnings,
        model: arm.model,
    })
}

/// Builds the model of one scenario arm (`index` 0 or 1, for error paths).
fn build_arm(spec: &ArmSpec, index: usize) -> Result<BuiltArm, ValidationErrors> {
    let field = format!("/arms/{index}/model");
    let base = frame_from_wire(&spec.base);
    let tool = frame_from_wire(&spec.tool);
    match &spec.model {
        ArmModelSpec::Builtin(name) if name == "puma560" => {
            let model = dh::from_robot(&builtin::puma560_spec(), base, tool, &field)?;
            Ok(BuiltArm {
                damping: JVec::zeros(),
                ready: jvec(&builtin::PUMA560_READY),
                label: "puma560".into(),
                warnings: Vec::new(),
                model,
            })
        }
        ArmModelSpec::Builtin(name) => match builtin::urdf_robot(name) {
            Some(b) => urdf_arm(
                &UrdfModelSpec {
                    builtin: Some(name.clone()),
                    ..UrdfModelSpec::default()
                },
                Some(b),
                base,
                tool,
                &field,
            ),
            None => Err(err(
                field,
                format!(
                    "unknown built-in robot {name:?}; built-in robots: \"puma560\", \"panda\", \"ur5\""
                ),
            )),
        },
        ArmModelSpec::Dh(robot) => {
            let model = dh::from_robot(robot, base, tool, &field)?;
            Ok(BuiltArm {
                damping: JVec::zeros(),
                ready: ik::mid_range(&model),
                label: model.name.clone(),
                warnings: model.inertia_warnings(),
                model,
            })
        }
        ArmModelSpec::Urdf(u) => {
            let builtin = match &u.builtin {
                Some(name) => Some(builtin::urdf_robot(name).ok_or_else(|| {
                    err(
                        format!("{field}/builtin"),
                        format!("unknown built-in URDF robot {name:?}; built-in URDF robots: \"panda\", \"ur5\""),
                    )
                })?),
                None => None,
            };
            urdf_arm(u, builtin, base, tool, &field)
        }
    }
}

/// Checks that a per-arm vector has the arm's length.
fn arm_vector(
    values: &[f64],
    n: usize,
    field: &str,
    what: &str,
    arm: &ArmModel,
) -> Result<JVec, ValidationErrors> {
    if values.len() != n {
        return Err(err(
            field,
            format!(
                "{} values expected ({what}, one per joint of arm {}: {}), got {}",
                n,
                arm.name,
                arm.joint_names.join(", "),
                values.len()
            ),
        ));
    }
    Ok(jvec(values))
}

fn mat3(m: &[[f64; 3]; 3]) -> Mat3 {
    Mat3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

/// The initial configuration of arm `i` by inverse kinematics.
fn solve_ik(
    s: &Scenario,
    arm: &BuiltArm,
    i: usize,
    pose0: &Frame,
    grasp: &Frame,
) -> Result<JVec, ValidationErrors> {
    let m = &arm.model;
    // The given seed first, then the robot's ready pose, then perturbed starts.
    let seeds = match &s.arms[i].q_seed {
        Some(v) => vec![
            arm_vector(v, m.n, &format!("/arms/{i}/q_seed"), "q_seed", m)?,
            arm.ready,
        ],
        None => vec![arm.ready],
    };
    let target = pose0.compose(grasp);
    ik::solve_seeded(m, &target, &seeds).map_err(|f| {
        let problem = match f {
            ik::IkFailure::Unreachable { position, angle } => format!(
                "arm {} cannot reach its grasp of the object at object.pose0 inside its joint ranges: the inverse kinematics (from {}, the ready pose and perturbed starts) ends at best {position:.3e} m and {angle:.3e} rad away from it; move the object or the arm's base, or give a q_seed near a solution",
                i + 1,
                if s.arms[i].q_seed.is_some() { "q_seed" } else { "the default seed" },
            ),
            ik::IkFailure::Singular { measure } => format!(
                "the configuration that reaches the grasp of arm {} is within {} of a singularity (scaled singular-value ratio {measure:.2e}); move the object or give another q_seed",
                i + 1,
                ik::IK_SINGULARITY_TOLERANCE
            ),
            ik::IkFailure::JointLimit { joint, q, limits } => format!(
                "no configuration inside the joint ranges reaches the grasp of arm {} (from every start tried); the best one that reaches it puts joint {:?} at {q:.4}, outside its range [{}, {}] less a margin of {}; move the object or give another q_seed",
                i + 1,
                m.joint_names.get(joint).map_or("?", String::as_str),
                limits[0],
                limits[1],
                ik::IK_LIMIT_MARGIN,
            ),
        };
        err("/object/pose0", problem)
    })
}

impl Simulation {
    /// Validates and compiles a scenario.
    pub fn new(s: &Scenario) -> Result<Self, ValidationErrors> {
        s.validate()?;
        let mut warnings = Vec::new();
        let built = [build_arm(&s.arms[0], 0)?, build_arm(&s.arms[1], 1)?];
        for b in &built {
            warnings.extend(b.warnings.iter().cloned());
        }
        let n = [built[0].model.n, built[1].model.n];
        let inertia = mat3(&s.object.inertia);
        let inertia = (inertia + inertia.transpose()) * 0.5;
        if inertia.try_inverse().is_none() {
            return Err(FieldError::new("/object/inertia", "inertia is singular").into());
        }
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
        // Initial configuration: given, or solved by inverse kinematics.
        let pose0 = s.object.pose0.as_ref().map(frame_from_wire);
        let mut q0 = [JVec::zeros(); 2];
        let mut qd0 = [JVec::zeros(); 2];
        for i in 0..2 {
            let m = &built[i].model;
            let spec = &s.arms[i];
            q0[i] = match (&spec.q0, &pose0) {
                (Some(v), _) => arm_vector(v, m.n, &format!("/arms/{i}/q0"), "q0", m)?,
                (None, Some(p)) => solve_ik(s, &built[i], i, p, &grasps[i])?,
                (None, None) => return Err(err(format!("/arms/{i}/q0"), "q0 is missing")),
            };
            if let Some(v) = &spec.qd0 {
                qd0[i] = arm_vector(v, m.n, &format!("/arms/{i}/qd0"), "qd0", m)?;
            }
        }
        let [b0, b1] = built;
        let mut arms = [b0.model, b1.model];
        let labels = [b0.label, b1.label];
        let dampings = [b0.damping, b1.damping];
        for i in 0..2 {
            arms[i].friction = match &s.arms[i].friction {
                Some(v) => arm_vector(
                    v,
                    n[i],
                    &format!("/arms/{i}/friction"),
                    "viscous friction",
                    &arms[i],
                )?,
                None => dampings[i],
            };
        }
        let stab = s.sim.stabilization();
        let model = ChainModel {
            arms,
            object: ObjectModel {
                mass: s.object.mass,
                inertia,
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
        let kd_arm = |i: usize| {
            k.kd_arm(i, n).map(jvec).ok_or_else(|| {
                err(
                    "/controller/kd",
                    format!(
                        "{} values: give n_1 + n_2 = {} values (arm 1's {}, then arm 2's {}){}",
                        k.kd.len(),
                        n[0] + n[1],
                        n[0],
                        n[1],
                        if n[0] == n[1] {
                            format!(", or {} values used for both arms", n[0])
                        } else {
                            String::new()
                        }
                    ),
                )
            })
        };
        let kd = model.stack(&kd_arm(0)?, &kd_arm(1)?);
        let gc = &k.gravity_compensation;
        let link_mass_scale = match &gc.link_mass_scale {
            None => [JVec::repeat(1.0); 2],
            Some(v) if v.len() == n[0] + n[1] => [jvec(&v[..n[0]]), jvec(&v[n[0]..])],
            Some(v) => {
                return Err(err(
                    "/controller/gravity_compensation/link_mass_scale",
                    format!(
                        "{} values expected (one per moving body: arm 1's {}, then arm 2's {}), got {}",
                        n[0] + n[1],
                        n[0],
                        n[1],
                        v.len()
                    ),
                ));
            }
        };
        let scale_exact = gc
            .link_mass_scale
            .as_ref()
            .is_none_or(|v| v.iter().all(|x| *x == 1.0));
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
            let lim: Vec<JVec> = (0..2)
                .map(|i| {
                    model.arms[i].torque_limits.ok_or_else(|| {
                        FieldError::new(
                            "/controller/torque_saturation",
                            format!(
                                "arm {} has no torque limits to saturate at (torque_limits_reference of a DH robot, limit effort of a URDF joint)",
                                i + 1
                            ),
                        )
                    })
                })
                .collect::<Result<_, _>>()?;
            Some(model.stack(&lim[0], &lim[1]))
        } else {
            None
        };
        let controller = TaskSpaceLaw {
            law: k.law,
            kp: stack(&kp_arm, &kp_arm),
            kd,
            sigma: Vec6::from_column_slice(&k.sigma),
            force_feedback,
            gravity: GravityCompensation {
                enabled: gc.enabled,
                object_mass: gc.object_mass,
                link_mass_scale,
                exact: gc.object_mass == s.object.mass && scale_exact,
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
            q: model.stack(&q0[0], &q0[1]),
            qd: model.stack(&qd0[0], &qd0[1]),
            energy: nalgebra::Vector3::zeros(),
        };
        // Checks at t = 0.
        let mut data = ChainData::default();
        update_positions(&model, &x0.q, &mut data);
        update_dynamics(&model, &x0.qd, &mut data);
        for i in 0..2 {
            let arm = &model.arms[i];
            if let Err(e) = Cholesky::new_n(&data.mass[i], arm.n) {
                return Err(err(
                    format!("/arms/{i}/model"),
                    format!(
                        "the mass matrix of arm {} is singular at the start: joint {:?} moves no mass or no inertia about its axis ({} and the bodies after it are massless or degenerate; pivot {:.3e}); give those links mass, or lock the joint",
                        i + 1,
                        arm.joint_names.get(e.index).map_or("?", String::as_str),
                        arm.body_name(e.index),
                        e.pivot
                    ),
                ));
            }
            let measure = ik::singularity_measure(arm, &data.kin[i]);
            if measure < SINGULARITY_TOLERANCE {
                let field = if s.object.pose0.is_some() {
                    "/object/pose0".to_string()
                } else {
                    format!("/arms/{i}/q0")
                };
                return Err(err(
                    field,
                    format!(
                        "the Jacobian of arm {} is singular at the start (smallest/largest singular value of the Jacobian with its linear rows divided by the arm's reach = {measure:.2e} < {SINGULARITY_TOLERANCE:e})",
                        i + 1
                    ),
                ));
            }
            for j in 0..arm.n {
                if let Some([lo, hi]) = arm.joints[j].limits
                    && !(lo..=hi).contains(&x0.q[model.offset(i) + j])
                {
                    warnings.push(format!(
                        "arm {} joint {:?} starts at {}, outside its range [{lo}, {hi}]",
                        i + 1,
                        arm.joint_names[j],
                        x0.q[model.offset(i) + j]
                    ));
                }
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
        let source = if s.object.pose0.is_some() {
            "inverse_kinematics"
        } else {
            "given"
        };
        let reports = std::array::from_fn(|i| {
            let arm = &model.arms[i];
            ArmReport {
                model: labels[i].clone(),
                n: arm.n,
                joint_names: arm.joint_names.clone(),
                joint_types: (0..arm.n)
                    .map(|j| arm.joints[j].kind.as_str().to_string())
                    .collect(),
                q0: q0[i].as_slice()[..arm.n].to_vec(),
                q0_source: source.to_string(),
            }
        });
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
            arms: reports,
        })
    }
}
