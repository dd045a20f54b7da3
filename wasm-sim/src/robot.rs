//! Serial 6R arms in standard Denavit-Hartenberg convention: the immutable [`ArmModel`],
//! the per-state [`ArmKinematics`], and the algorithms over them (forward kinematics,
//! geometric Jacobian, `Jdot qd`, RNEA, CRBA, gravity torque).
//!
//! Everything is computed in world axes. Joint `j` (0-based) rotates about the z axis of
//! DH frame `j` (`z_{j}` here, the paper's `z_{j-1}` in 1-based numbering); link `j` is
//! fixed to DH frame `j + 1`.

use crate::spatial::*;
use coopsim_api::{ArmModelSpec, ArmSpec, FieldError, RobotSpec};

/// The built-in PUMA 560 (Corke's parameters, `puma560.json`).
pub const PUMA560_JSON: &str = include_str!("puma560.json");

/// One revolute DH joint: `T_{j-1,j} = Rz(q + offset) Tz(d) Tx(a) Rx(alpha)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joint {
    pub a: f64,
    pub d: f64,
    pub alpha: f64,
    pub offset: f64,
    cos_alpha: f64,
    sin_alpha: f64,
    pub qlim: Option<[f64; 2]>,
}

impl Joint {
    pub fn new(a: f64, d: f64, alpha: f64, offset: f64, qlim: Option<[f64; 2]>) -> Self {
        Self {
            a,
            d,
            alpha,
            offset,
            cos_alpha: alpha.cos(),
            sin_alpha: alpha.sin(),
            qlim,
        }
    }

    /// `T_{j-1,j}(q)`.
    #[inline]
    pub fn transform(&self, q: f64) -> Frame {
        let (st, ct) = (q + self.offset).sin_cos();
        let (ca, sa) = (self.cos_alpha, self.sin_alpha);
        Frame {
            rot: Mat3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca),
            pos: Vec3::new(self.a * ct, self.a * st, self.d),
        }
    }
}

/// Inertial parameters of one link, in the link's DH frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Mass [kg].
    pub mass: f64,
    /// Centre of mass in the link frame [m].
    pub com: Vec3,
    /// Inertia about the centre of mass, link-frame axes [kg m^2].
    pub inertia: Mat3,
}

/// An arm: immutable after construction. One model serves any number of states.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmModel {
    pub name: String,
    pub joints: [Joint; 6],
    pub links: [Link; 6],
    /// `X_W_0`: DH frame 0 in the world.
    pub base: Frame,
    /// `X_6_T`: tool frame in DH frame 6.
    pub tool: Frame,
    /// Diagonal viscous friction F [N m s/rad].
    pub friction: Vec6,
    /// Torque limits [N m] (reference values; used for warnings and optional saturation).
    pub torque_limits: Option<Vec6>,
}

impl ArmModel {
    /// Builds a model from a robot description with the given base and tool poses.
    /// `field` is the JSON pointer of the robot, for error messages.
    pub fn from_robot(
        robot: &RobotSpec,
        base: Frame,
        tool: Frame,
        friction: Vec6,
        field: &str,
    ) -> Result<Self, FieldError> {
        if robot.joints.len() != 6 || robot.links.len() != 6 {
            return Err(FieldError::new(
                field,
                format!(
                    "exactly 6 joints and 6 links are supported, got {} and {}",
                    robot.joints.len(),
                    robot.links.len()
                ),
            ));
        }
        let joints = std::array::from_fn(|j| {
            let s = &robot.joints[j];
            Joint::new(s.a, s.d, s.alpha, s.offset, s.qlim)
        });
        let links = std::array::from_fn(|j| {
            let s = &robot.links[j];
            let i = &s.inertia_about_com;
            Link {
                mass: s.mass,
                com: vec3(&s.com),
                inertia: Mat3::new(
                    i[0][0], i[0][1], i[0][2], i[1][0], i[1][1], i[1][2], i[2][0], i[2][1], i[2][2],
                ),
            }
        });
        let torque_limits = robot
            .torque_limits_reference
            .as_ref()
            .filter(|t| t.values.len() == 6)
            .map(|t| Vec6::from_column_slice(&t.values));
        Ok(Self {
            name: robot.name.clone().unwrap_or_else(|| "custom".to_string()),
            joints,
            links,
            base,
            tool,
            friction,
            torque_limits,
        })
    }

    /// Builds the model of one scenario arm (`index` 0 or 1, for error paths).
    pub fn from_spec(spec: &ArmSpec, index: usize) -> Result<Self, FieldError> {
        let field = format!("/arms/{index}/model");
        let base = frame_from_wire(&spec.base);
        let tool = frame_from_wire(&spec.tool);
        let friction = Vec6::from_column_slice(&spec.friction);
        match &spec.model {
            ArmModelSpec::Builtin(name) if name == "puma560" => {
                Self::from_robot(&puma560_spec(), base, tool, friction, &field)
            }
            ArmModelSpec::Builtin(name) => Err(FieldError::new(
                field,
                format!("unknown built-in robot {name:?}; built-in robots: \"puma560\""),
            )),
            ArmModelSpec::Inline(robot) => Self::from_robot(robot, base, tool, friction, &field),
        }
    }

    /// Warnings about physically inconsistent link inertias (triangle inequality).
    pub fn inertia_warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        for (j, link) in self.links.iter().enumerate() {
            let e = link.inertia.symmetric_eigen().eigenvalues;
            let (a, b, c) = (e[0], e[1], e[2]);
            let slack = 1e-12 * (a + b + c).abs().max(1e-300);
            if a + b < c - slack || a + c < b - slack || b + c < a - slack {
                out.push(format!(
                    "link {} of {}: principal inertias ({a:.6}, {b:.6}, {c:.6}) kg m^2 violate the triangle inequality (physically inconsistent, kept as given)",
                    j + 1,
                    self.name
                ));
            }
        }
        out
    }
}

/// The built-in PUMA 560 description.
pub fn puma560_spec() -> RobotSpec {
    serde_json::from_str(PUMA560_JSON).expect("embedded puma560.json is valid")
}

/// Kinematic quantities of one arm at one configuration (the "data" of one state).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmKinematics {
    /// `X_W_j` for DH frames j = 0..6 (frame 0 is the base).
    pub frames: [Frame; 7],
    /// `X_W_T`: the tool frame (the paper's end effector).
    pub tool: Frame,
    /// Centres of mass of the six links, world [m].
    pub com: [Vec3; 6],
    /// Link inertias about their centres of mass, world axes [kg m^2].
    pub inertia: [Mat3; 6],
    /// Geometric Jacobian of the tool origin, rows [linear; angular], world axes.
    pub jacobian: Mat6,
}

impl Default for ArmKinematics {
    fn default() -> Self {
        Self {
            frames: [Frame::IDENTITY; 7],
            tool: Frame::IDENTITY,
            com: [Vec3::zeros(); 6],
            inertia: [Mat3::zeros(); 6],
            jacobian: Mat6::zeros(),
        }
    }
}

impl ArmKinematics {
    /// Joint axis (world) of joint `j` (0-based).
    #[inline]
    pub fn axis(&self, j: usize) -> Vec3 {
        self.frames[j].rot.column(2).into_owned()
    }
}

/// Forward kinematics: DH frames, tool frame, link centres of mass and inertias in
/// world axes, and the geometric Jacobian `J` (`v = [p_dot; omega] = J q_dot`).
pub fn forward_kinematics(model: &ArmModel, q: &Vec6, kin: &mut ArmKinematics) {
    let mut x = model.base;
    kin.frames[0] = x;
    for j in 0..6 {
        x = x.compose(&model.joints[j].transform(q[j]));
        kin.frames[j + 1] = x;
        let link = &model.links[j];
        kin.com[j] = x.transform_point(&link.com);
        kin.inertia[j] = x.rot * link.inertia * x.rot.transpose();
    }
    kin.tool = x.compose(&model.tool);
    let p = kin.tool.pos;
    for j in 0..6 {
        let z = kin.axis(j);
        let lin = z.cross(&(p - kin.frames[j].pos));
        kin.jacobian
            .fixed_view_mut::<6, 1>(0, j)
            .copy_from(&vec6(&lin, &z));
    }
}

/// Recursive Newton-Euler: `tau = M(q) qdd + C(q, qd) qd + g(q)` (no friction), and the
/// classical acceleration of the tool origin `[p_ddot; omega_dot]` for the given `qdd`
/// (with `qdd = 0` this is `Jdot qd`). `gravity` is the world gravity acceleration.
///
/// # Equations
/// Outward: `w_j = w_{j-1} + z_j qd_j`, `wd_j = wd_{j-1} + z_j qdd_j + w_{j-1} x z_j qd_j`,
/// `a_{o_j} = a_{o_{j-1}} + wd_j x r + w_j x (w_j x r)`; inward: Newton and Euler about the
/// joint axis point, `tau_j = z_j . n_j`.
pub fn rnea(
    model: &ArmModel,
    kin: &ArmKinematics,
    qd: &Vec6,
    qdd: &Vec6,
    gravity: &Vec3,
) -> (Vec6, Vec6) {
    let mut w = Vec3::zeros();
    let mut wd = Vec3::zeros();
    let mut a = Vec3::zeros();
    let mut force = [Vec3::zeros(); 6];
    let mut moment = [Vec3::zeros(); 6];
    for j in 0..6 {
        let z = kin.axis(j);
        let zqd = z * qd[j];
        wd += z * qdd[j] + w.cross(&zqd);
        w += zqd;
        let r = kin.frames[j + 1].pos - kin.frames[j].pos;
        a += wd.cross(&r) + w.cross(&w.cross(&r));
        let rc = kin.com[j] - kin.frames[j + 1].pos;
        let ac = a + wd.cross(&rc) + w.cross(&w.cross(&rc));
        let link = &model.links[j];
        force[j] = link.mass * (ac - gravity);
        let iw = kin.inertia[j] * w;
        moment[j] = kin.inertia[j] * wd + w.cross(&iw);
    }
    let rt = kin.tool.pos - kin.frames[6].pos;
    let a_tool = a + wd.cross(&rt) + w.cross(&w.cross(&rt));
    let mut tau = Vec6::zeros();
    let mut f = Vec3::zeros();
    let mut n = Vec3::zeros();
    for j in (0..6).rev() {
        let o = kin.frames[j].pos;
        // n is the moment about o_{j+1}; shift it to o_j, add link j's own terms.
        n += (kin.frames[j + 1].pos - o).cross(&f) + moment[j] + (kin.com[j] - o).cross(&force[j]);
        f += force[j];
        tau[j] = kin.axis(j).dot(&n);
    }
    (tau, vec6(&a_tool, &wd))
}

/// Joint-space mass matrix `M(q)` by the composite-rigid-body algorithm.
///
/// For joint `j` the composite of links `j..6` is accelerated by a unit `qdd_j`; the
/// wrench it needs, `f = z_j x (h - m o_j)`, `n = I_{o_j} z_j` (about `o_j`), projected on
/// the axes `z_i` (moment about `o_i`) gives column `j` of `M` for `i <= j`.
pub fn mass_matrix(model: &ArmModel, kin: &ArmKinematics) -> Mat6 {
    let mut m = Mat6::zeros();
    // Composite: mass, first moment sum(m c), inertia about the world origin.
    let mut mass = 0.0;
    let mut first = Vec3::zeros();
    let mut inertia_o = Mat3::zeros();
    for j in (0..6).rev() {
        let link = &model.links[j];
        let c = kin.com[j];
        mass += link.mass;
        first += link.mass * c;
        inertia_o +=
            kin.inertia[j] + link.mass * (c.norm_squared() * Mat3::identity() - c * c.transpose());
        let o = kin.frames[j].pos;
        let z = kin.axis(j);
        // Inertia of the composite about o (parallel-axis shift from the world origin).
        let i_about_o = inertia_o - 2.0 * first.dot(&o) * Mat3::identity()
            + first * o.transpose()
            + o * first.transpose()
            + mass * (o.norm_squared() * Mat3::identity() - o * o.transpose());
        let f = z.cross(&(first - mass * o));
        let n = i_about_o * z;
        for i in 0..=j {
            let oi = kin.frames[i].pos;
            let v = kin.axis(i).dot(&(n + (o - oi).cross(&f)));
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
    m
}

/// Gravity torque `g(q)` (the torque that balances gravity), with each link mass
/// multiplied by `mass_scale[j]` (all ones for the true model).
///
/// `g_j = z_j . ((sum_{k>=j} s_k m_k c_k - m_sub o_j) x (-gravity))`.
pub fn gravity_torque(
    model: &ArmModel,
    kin: &ArmKinematics,
    gravity: &Vec3,
    mass_scale: &[f64; 6],
) -> Vec6 {
    let mut tau = Vec6::zeros();
    let mut mass = 0.0;
    let mut first = Vec3::zeros();
    for j in (0..6).rev() {
        let m = model.links[j].mass * mass_scale[j];
        mass += m;
        first += m * kin.com[j];
        let o = kin.frames[j].pos;
        tau[j] = kin.axis(j).dot(&(first - mass * o).cross(&(-gravity)));
    }
    tau
}

/// Potential energy of the links in the gravity field, relative to the world origin [J],
/// with scaled link masses.
pub fn potential_energy(
    model: &ArmModel,
    kin: &ArmKinematics,
    gravity: &Vec3,
    mass_scale: &[f64; 6],
) -> f64 {
    (0..6)
        .map(|j| -model.links[j].mass * mass_scale[j] * gravity.dot(&kin.com[j]))
        .sum()
}
