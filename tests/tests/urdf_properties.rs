//! Property tests of arms cut out of URDF descriptions (SPEC §9), on generated robots.
//!
//! * Random URDF chains (6 to 8 moving joints of every kind, random origins and
//!   non-normalised axes, fixed and locked joints, massless links, off-chain branches that
//!   are locked and merged, XML noise): the library's mass matrix, gravity torque, tool
//!   pose and Jacobian against an independent evaluation written here from the URDF text's
//!   semantics (every link its own body, no merging), and the library's own identities
//!   (RNEA = M qdd + C qd + g, g = grad U, J = d(tool pose)/dq, Jdot qd, C qd from M by
//!   the Christoffel formula). Fixed and locked joints sit before the first and after
//!   the last arm joint, on the branches, and between arm joints (the last three tests:
//!   regression tests of a merging bug, where a fixed or locked joint between two arm
//!   joints made the rest of the chain merge into the body before it).
//! * The same mechanism written as a DH table and as a URDF (random robots and the
//!   PUMA 560): both paths give the same dynamics to rounding.
//! * A passive closed chain of two random URDF arms, set up by the library's inverse
//!   kinematics from `object.pose0`, conserves K + U.

use coopsim_api::{
    ArmModelSpec, ControlLaw, Integrator, JointSpec, LinkSpec, Pose, RobotSpec, Scenario,
    UrdfModelSpec,
};
use coopsim_sim::dynamics::arm::*;
use coopsim_sim::dynamics::spatial::*;
use coopsim_sim::model::urdf::{ChainSpec, UrdfArm, UrdfRobot};
use coopsim_sim::model::{ArmModel, builtin, dh};
use coopsim_tests::*;
use nalgebra::{DMatrix, Matrix3, Rotation3, Unit, Vector3};
use std::collections::BTreeMap;
use std::f64::consts::PI;

// ---------------------------------------------------------------------------------------
// Tolerances
// ---------------------------------------------------------------------------------------

/// Two exact evaluations of one quantity in different operation orders (the library's
/// recursions on merged bodies against the test's sums over every link, or the DH path
/// against the URDF path), relative to the largest entry: rounding of a few hundred flops
/// (measured worst 1.8e-14); any modelling error (a misplaced frame, a mass merged
/// twice or not at all) is 1e-3 or larger.
const EXACT_TOL: f64 = 1e-12;

/// Symmetry of M: each entry pair comes from the same terms, so only rounding can differ.
const SYMMETRY_TOL: f64 = 1e-14;

/// Step of the central differences [rad, m, or the unit of qd times s].
const FD_STEP: f64 = 1e-5;

/// Central differences of smooth functions of O(1) configurations with step 1e-5:
/// truncation h^2 |f'''| / 6 ~ 1e-10 and rounding eps |f| / h ~ 1e-11, relative to the
/// largest entry (measured worst 1.2e-9, for C qd, which takes two differences of M); a
/// wrong column, sign or factor 2 is O(1).
const FD_TOL: f64 = 1e-7;

/// Gravity of every test [m/s^2], deliberately not along z, so that every body's mass and
/// centre of mass enter all three components.
const GRAVITY: Vec3 = Vec3::new(0.7, -1.3, -9.81);

// ---------------------------------------------------------------------------------------
// Error bookkeeping
// ---------------------------------------------------------------------------------------

/// The largest error seen per check (relative to the largest entry of the expected value),
/// printed at the end of each test (`--nocapture`) so that the tolerances can be judged.
#[derive(Default)]
struct Worst(BTreeMap<&'static str, f64>);

impl Worst {
    #[track_caller]
    fn check(&mut self, what: &'static str, ctx: &str, actual: &[f64], expected: &[f64], tol: f64) {
        assert_eq!(actual.len(), expected.len(), "{ctx}: {what}: length");
        let scale = expected
            .iter()
            .fold(f64::MIN_POSITIVE, |m, x| m.max(x.abs()));
        let (mut err, mut at) = (0.0f64, 0);
        for (i, (a, b)) in actual.iter().zip(expected).enumerate() {
            let e = (a - b).abs() / scale;
            assert!(
                e.is_finite(),
                "{ctx}: {what}[{i}] is not finite: {a} vs {b}"
            );
            if e > err {
                (err, at) = (e, i);
            }
        }
        assert!(
            err <= tol,
            "{ctx}: {what}[{at}]: got {:e}, expected {:e}; error {err:.3e} of the largest entry {scale:.3e} > {tol:e}\n actual   = {actual:?}\n expected = {expected:?}",
            actual[at],
            expected[at]
        );
        let w = self.0.entry(what).or_insert(0.0);
        *w = w.max(err);
    }

    fn print(&self, test: &str) {
        for (k, v) in &self.0 {
            println!("{test}: worst {k}: {v:.3e}");
        }
    }
}

// ---------------------------------------------------------------------------------------
// A robot description (the test's own model of the URDF text it writes)
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Revolute => "revolute",
            Kind::Continuous => "continuous",
            Kind::Prismatic => "prismatic",
            Kind::Fixed => "fixed",
        }
    }
}

#[derive(Debug, Clone)]
struct Inertial {
    mass: f64,
    xyz: [f64; 3],
    rpy: [f64; 3],
    /// ixx, ixy, ixz, iyy, iyz, izz about the centre of mass, inertial-frame axes.
    inertia: [f64; 6],
}

#[derive(Debug, Clone)]
struct Link {
    name: String,
    inertial: Option<Inertial>,
}

#[derive(Debug, Clone)]
struct JointDesc {
    name: String,
    kind: Kind,
    parent: usize,
    child: usize,
    xyz: [f64; 3],
    rpy: [f64; 3],
    /// As written (not normalised); `None`: no `<axis>` element (URDF default x).
    axis: Option<[f64; 3]>,
    /// `limit lower/upper` as written (ignored by URDF semantics for continuous joints).
    limits: Option<[f64; 2]>,
    effort: Option<f64>,
    damping: Option<f64>,
    mimic: Option<String>,
}

fn joint(
    name: &str,
    kind: Kind,
    xyz: [f64; 3],
    rpy: [f64; 3],
    axis: Option<[f64; 3]>,
) -> JointDesc {
    JointDesc {
        name: name.to_string(),
        kind,
        parent: usize::MAX,
        child: usize::MAX,
        xyz,
        rpy,
        axis,
        limits: None,
        effort: None,
        damping: None,
        mimic: None,
    }
}

fn link(name: &str, inertial: Option<Inertial>) -> Link {
    Link {
        name: name.to_string(),
        inertial,
    }
}

/// A URDF robot as the test writes it. Links are created parent first (link 0 is the
/// root), joints in creation order, so one pass computes every pose.
#[derive(Debug, Clone, Default)]
struct Robot {
    name: String,
    links: Vec<Link>,
    joints: Vec<JointDesc>,
    base_link: String,
    tip_link: String,
    locked: BTreeMap<String, f64>,
    /// The arm's joints (indices into `joints`), base to tip.
    arm: Vec<usize>,
}

impl Robot {
    fn root(&mut self, l: Link) -> usize {
        assert!(self.links.is_empty());
        self.links.push(l);
        0
    }

    /// Adds `j` from link `parent` to the new link `child`; returns (joint, child link).
    fn attach(&mut self, parent: usize, mut j: JointDesc, child: Link) -> (usize, usize) {
        self.links.push(child);
        j.parent = parent;
        j.child = self.links.len() - 1;
        self.joints.push(j);
        (self.joints.len() - 1, self.links.len() - 1)
    }

    fn link_id(&self, name: &str) -> usize {
        self.links.iter().position(|l| l.name == name).unwrap()
    }

    fn n(&self) -> usize {
        self.arm.len()
    }

    fn arm_joint(&self, k: usize) -> &JointDesc {
        &self.joints[self.arm[k]]
    }
}

// ---------------------------------------------------------------------------------------
// The random robot generator
// ---------------------------------------------------------------------------------------

fn r3(rng: &mut TestRng, r: f64) -> [f64; 3] {
    [rng.uniform(-r, r), rng.uniform(-r, r), rng.uniform(-r, r)]
}

fn chance(rng: &mut TestRng, p: f64) -> bool {
    rng.uniform(0.0, 1.0) < p
}

fn pick(rng: &mut TestRng, n: usize) -> usize {
    ((rng.uniform(0.0, 1.0) * n as f64) as usize).min(n - 1)
}

/// Random origin: xyz in [-0.3, 0.3], rpy in [-pi, pi]; sometimes exactly zero (then the
/// attribute is left out of the XML and the URDF default applies).
fn random_origin(rng: &mut TestRng) -> ([f64; 3], [f64; 3]) {
    let xyz = if chance(rng, 0.1) {
        [0.0; 3]
    } else {
        r3(rng, 0.3)
    };
    let rpy = if chance(rng, 0.1) {
        [0.0; 3]
    } else {
        r3(rng, PI)
    };
    (xyz, rpy)
}

/// A random axis, not normalised and not along a coordinate axis; sometimes absent (the
/// URDF default (1, 0, 0)).
fn random_axis(rng: &mut TestRng) -> Option<[f64; 3]> {
    if chance(rng, 0.1) {
        return None;
    }
    loop {
        let v = r3(rng, 1.0);
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if n > 0.3 && v.iter().all(|c| c.abs() > 0.05 * n) {
            let s = rng.uniform(0.3, 3.0) / n;
            return Some([v[0] * s, v[1] * s, v[2] * s]);
        }
    }
}

/// A physically valid inertia about the centre of mass: R diag(a, b, c) R^T with
/// a = m (sy + sz), b = m (sx + sz), c = m (sx + sy) (the triangle inequality holds) for
/// second moments s of a random mass distribution, R random.
fn random_inertia(rng: &mut TestRng, mass: f64) -> Matrix3<f64> {
    let s: Vec<f64> = (0..3).map(|_| rng.uniform(1e-4, 0.03)).collect();
    let d = Matrix3::from_diagonal(&Vector3::new(
        mass * (s[1] + s[2]),
        mass * (s[0] + s[2]),
        mass * (s[0] + s[1]),
    ));
    let r = Rotation3::from_euler_angles(
        rng.uniform(-PI, PI),
        rng.uniform(-PI, PI),
        rng.uniform(-PI, PI),
    )
    .into_inner();
    let i = r * d * r.transpose();
    (i + i.transpose()) * 0.5
}

fn six(i: &Matrix3<f64>) -> [f64; 6] {
    [
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)],
    ]
}

fn random_inertial(rng: &mut TestRng) -> Inertial {
    let mass = rng.uniform(0.1, 5.0);
    let (xyz, rpy) = random_origin(rng);
    Inertial {
        mass,
        xyz,
        rpy,
        inertia: six(&random_inertia(rng, mass)),
    }
}

fn maybe_inertial(rng: &mut TestRng, p: f64) -> Option<Inertial> {
    chance(rng, p).then(|| random_inertial(rng))
}

/// A moving joint of a random kind with random geometry, limits, effort and damping.
fn random_moving(rng: &mut TestRng, name: &str, allow_prismatic: bool) -> JointDesc {
    let kind = if allow_prismatic && chance(rng, 0.2) {
        Kind::Prismatic
    } else if chance(rng, 0.6) {
        Kind::Revolute
    } else {
        Kind::Continuous
    };
    let (xyz, rpy) = random_origin(rng);
    let mut j = joint(name, kind, xyz, rpy, random_axis(rng));
    j.limits = match kind {
        Kind::Revolute => Some([-rng.uniform(2.0, 4.0), rng.uniform(2.0, 4.0)]),
        Kind::Prismatic => Some([-rng.uniform(0.4, 0.6), rng.uniform(0.4, 0.6)]),
        // Written, and to be ignored: a continuous joint has no position limits.
        _ => chance(rng, 0.5).then_some([-1.0, 1.0]),
    };
    j.effort = chance(rng, 0.7).then(|| rng.uniform(10.0, 200.0));
    j.damping = chance(rng, 0.6).then(|| rng.uniform(0.0, 2.0));
    j
}

/// A random robot with an arm of 6 to 8 moving joints from `base` to `tip`.
///
/// Above the arm: a root `world` and a `pedestal` (fixed joints, with mass), a `head` on a
/// revolute joint hanging from `base` and sometimes a `mount` link before the first arm
/// joint: all fixed to the world. Below: the arm's links (massive or not; the last two
/// always massive), and locked branches merged into the arm: an extension below the tip
/// (revolute, locked at a value), two fingers (prismatic; one locked at 2 cm, the other a
/// mimic left at 0), a sensor (fixed), a cable guide (continuous, left at 0) and a camera
/// on a massless bracket (revolute, locked at a value).
///
/// With `rigid_between`, fixed joints (spacer links, massive or not) and sometimes one
/// chain joint named in `locked_joints` also sit between moving joints.
fn random_robot(seed: u64, rigid_between: bool) -> Robot {
    let mut rng = TestRng::new(seed);
    let rng = &mut rng;
    let mut r = Robot {
        name: format!("random{seed}"),
        ..Robot::default()
    };
    let world = r.root(link("world", Some(random_inertial(rng))));
    let (xyz, rpy) = random_origin(rng);
    let (_, pedestal) = r.attach(
        world,
        joint("world_to_pedestal", Kind::Fixed, xyz, rpy, None),
        link("pedestal", Some(random_inertial(rng))),
    );
    let (xyz, rpy) = random_origin(rng);
    let (_, base) = r.attach(
        pedestal,
        joint("pedestal_to_base", Kind::Fixed, xyz, rpy, random_axis(rng)),
        link("base", Some(random_inertial(rng))),
    );
    let head = random_moving(rng, "head_pan", false);
    r.attach(base, head, link("head", Some(random_inertial(rng))));
    let mut cur = base;
    if chance(rng, 0.5) {
        let (xyz, rpy) = random_origin(rng);
        cur = r
            .attach(
                cur,
                joint("base_to_mount", Kind::Fixed, xyz, rpy, None),
                link("mount", Some(random_inertial(rng))),
            )
            .1;
    }
    let n = 6 + pick(rng, 3);
    // One chain joint named in locked_joints: before the first arm joint, or (with
    // rigid_between) anywhere.
    let locked_slot = if chance(rng, 0.5) {
        Some(if rigid_between { pick(rng, n + 1) } else { 0 })
    } else {
        None
    };
    let slots = n + usize::from(locked_slot.is_some());
    let mut prismatic = 0;
    let mut k = 0;
    let mut moving_links = Vec::new();
    for slot in 0..slots {
        if rigid_between && slot > 0 && chance(rng, 0.4) {
            let (xyz, rpy) = random_origin(rng);
            let inertial = maybe_inertial(rng, 0.5);
            cur = r
                .attach(
                    cur,
                    joint(&format!("spacer_joint{slot}"), Kind::Fixed, xyz, rpy, None),
                    link(&format!("spacer{slot}"), inertial),
                )
                .1;
        }
        let locked = locked_slot == Some(slot);
        let name = if locked {
            "chain_locked".to_string()
        } else {
            format!("j{k}")
        };
        let j = random_moving(rng, &name, prismatic < 2);
        if j.kind == Kind::Prismatic {
            prismatic += 1;
        }
        let massive = k + 2 >= n || chance(rng, 0.75);
        let inertial = massive.then(|| random_inertial(rng));
        let (jk, l) = r.attach(cur, j, link(&format!("l{slot}"), inertial));
        if locked {
            let v = rng.uniform(-1.0, 1.0);
            r.locked.insert(name, v);
        } else {
            r.arm.push(jk);
            k += 1;
            moving_links.push(l);
        }
        cur = l;
    }
    assert_eq!(r.arm.len(), n);
    let (xyz, rpy) = random_origin(rng);
    let inertial = maybe_inertial(rng, 0.5);
    let (_, flange) = r.attach(
        cur,
        joint("flange_joint", Kind::Fixed, xyz, rpy, None),
        link("flange", inertial),
    );
    let (xyz, rpy) = random_origin(rng);
    let (_, tip) = r.attach(
        flange,
        joint("tip_joint", Kind::Fixed, xyz, rpy, None),
        link("tip", None),
    );
    r.base_link = "base".into();
    r.tip_link = "tip".into();
    // Below the tip: an extension held at a value.
    let ext = random_moving(rng, "tip_ext_joint", false);
    r.attach(tip, ext, link("tip_ext", Some(random_inertial(rng))));
    let v = rng.uniform(-1.0, 1.0);
    r.locked.insert("tip_ext_joint".into(), v);
    // A gripper on one of the arm's links (usually the last).
    let hand = if chance(rng, 0.6) {
        *moving_links.last().unwrap()
    } else {
        moving_links[pick(rng, n)]
    };
    let mut f1 = random_moving(rng, "finger_joint1", false);
    f1.kind = Kind::Prismatic;
    f1.limits = Some([0.0, 0.04]);
    r.attach(hand, f1, link("finger1", Some(random_inertial(rng))));
    r.locked.insert("finger_joint1".into(), 0.02);
    let mut f2 = random_moving(rng, "finger_joint2", false);
    f2.kind = Kind::Prismatic;
    f2.mimic = Some("finger_joint1".into());
    r.attach(hand, f2, link("finger2", Some(random_inertial(rng))));
    // A sensor on a fixed joint, a cable guide left at 0, a camera on a massless bracket.
    let (xyz, rpy) = random_origin(rng);
    let at = moving_links[pick(rng, n)];
    r.attach(
        at,
        joint("sensor_joint", Kind::Fixed, xyz, rpy, None),
        link("sensor", Some(random_inertial(rng))),
    );
    let mut cable = random_moving(rng, "cable_joint", false);
    cable.kind = Kind::Continuous;
    let at = moving_links[pick(rng, n)];
    r.attach(at, cable, link("cable", Some(random_inertial(rng))));
    let (xyz, rpy) = random_origin(rng);
    let at = moving_links[pick(rng, n)];
    let (_, bracket) = r.attach(
        at,
        joint("bracket_joint", Kind::Fixed, xyz, rpy, None),
        link("bracket", None),
    );
    let tilt = random_moving(rng, "camera_tilt", false);
    r.attach(bracket, tilt, link("camera", Some(random_inertial(rng))));
    let v = rng.uniform(-1.5, 1.5);
    r.locked.insert("camera_tilt".into(), v);
    r
}

// ---------------------------------------------------------------------------------------
// URDF text
// ---------------------------------------------------------------------------------------

/// A number as text: shortest round-trip decimal, sometimes in exponent form or padded.
fn num(rng: &mut TestRng, x: f64) -> String {
    let u = rng.uniform(0.0, 1.0);
    if u < 0.2 {
        format!("{x:e}")
    } else if u < 0.3 {
        format!(" {x} ")
    } else {
        format!("{x}")
    }
}

fn nums(rng: &mut TestRng, xs: &[f64]) -> String {
    let parts: Vec<String> = xs.iter().map(|x| format!("{x}")).collect();
    let sep = if chance(rng, 0.2) { "  " } else { " " };
    let text = parts.join(sep);
    if chance(rng, 0.1) {
        format!(" {text}\t")
    } else {
        text
    }
}

fn shuffle<T>(rng: &mut TestRng, v: &mut [T]) {
    for i in (1..v.len()).rev() {
        let j = pick(rng, i + 1);
        v.swap(i, j);
    }
}

fn origin_xml(rng: &mut TestRng, xyz: &[f64; 3], rpy: &[f64; 3]) -> Option<String> {
    let mut attrs = Vec::new();
    if *xyz != [0.0; 3] {
        attrs.push(format!("xyz=\"{}\"", nums(rng, xyz)));
    }
    if *rpy != [0.0; 3] {
        attrs.push(format!("rpy=\"{}\"", nums(rng, rpy)));
    }
    if attrs.is_empty() && chance(rng, 0.7) {
        return None;
    }
    shuffle(rng, &mut attrs);
    Some(format!("<origin {}/>", attrs.join(" ")))
}

fn link_xml(rng: &mut TestRng, l: &Link) -> String {
    let mut parts = Vec::new();
    // Geometry with origins of its own, which the dynamics must not read.
    let visual_xyz = r3(rng, 1.0);
    parts.push(format!(
        "<visual><origin xyz=\"{}\" rpy=\"0.3 0.2 0.1\"/><geometry><box size=\"0.1 0.05 0.2\"/></geometry><material name=\"grey\"/></visual>",
        nums(rng, &visual_xyz)
    ));
    if chance(rng, 0.5) {
        parts.push("<collision><origin xyz=\"0.5 0.5 0.5\"/><geometry><cylinder radius=\"0.05\" length=\"0.3\"/></geometry></collision>".to_string());
    }
    if let Some(i) = &l.inertial {
        let mut inner = vec![format!("<mass value=\"{}\"/>", num(rng, i.mass))];
        if let Some(o) = origin_xml(rng, &i.xyz, &i.rpy) {
            inner.push(o);
        }
        let names = ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"];
        let mut attrs: Vec<String> = names
            .iter()
            .zip(&i.inertia)
            .map(|(n, v)| format!("{n}=\"{}\"", num(rng, *v)))
            .collect();
        shuffle(rng, &mut attrs);
        inner.push(format!("<inertia {}/>", attrs.join(" ")));
        inner.push("<!-- inertial data: <mass value=\"99\"/> -->".to_string());
        shuffle(rng, &mut inner);
        parts.push(format!(
            "<inertial>\n      {}\n    </inertial>",
            inner.join("\n      ")
        ));
    }
    shuffle(rng, &mut parts);
    format!(
        "  <link name=\"{}\">\n    {}\n  </link>",
        l.name,
        parts.join("\n    ")
    )
}

fn joint_xml(rng: &mut TestRng, r: &Robot, j: &JointDesc) -> String {
    let mut parts = vec![
        format!("<parent link=\"{}\"/>", r.links[j.parent].name),
        format!("<child link=\"{}\"/>", r.links[j.child].name),
    ];
    if let Some(o) = origin_xml(rng, &j.xyz, &j.rpy) {
        parts.push(o);
    }
    if let Some(a) = &j.axis {
        parts.push(format!("<axis xyz=\"{}\"/>", nums(rng, a)));
    }
    if j.kind != Kind::Fixed {
        let mut attrs = vec![format!("velocity=\"{}\"", num(rng, 2.5))];
        if let Some([lo, hi]) = j.limits {
            attrs.push(format!("lower=\"{}\"", num(rng, lo)));
            attrs.push(format!("upper=\"{}\"", num(rng, hi)));
        }
        if let Some(e) = j.effort {
            attrs.push(format!("effort=\"{}\"", num(rng, e)));
        }
        shuffle(rng, &mut attrs);
        parts.push(format!("<limit {}/>", attrs.join(" ")));
        if let Some(d) = j.damping {
            // `friction` (Coulomb) is ignored by the model.
            parts.push(format!(
                "<dynamics damping=\"{}\" friction=\"0.7\"/>",
                num(rng, d)
            ));
        }
        parts.push(
            "<safety_controller k_velocity=\"10\" soft_lower_limit=\"-1\" soft_upper_limit=\"1\"/>"
                .to_string(),
        );
    }
    if let Some(m) = &j.mimic {
        parts.push(format!(
            "<mimic joint=\"{m}\" multiplier=\"-1.5\" offset=\"0.01\"/>"
        ));
    }
    shuffle(rng, &mut parts);
    format!(
        "  <joint name=\"{}\" type=\"{}\">\n    {}\n  </joint>",
        j.name,
        j.kind.name(),
        parts.join("\n    ")
    )
}

/// The URDF document of `r`, elements in random order, with materials, `<gazebo>`,
/// `<transmission>` and comments (some containing tags) among them.
fn urdf_text(r: &Robot, seed: u64) -> String {
    let mut rng = TestRng::new(seed ^ 0x5EED_0F7E);
    let rng = &mut rng;
    let mut items: Vec<String> = r.links.iter().map(|l| link_xml(rng, l)).collect();
    for j in &r.joints {
        items.push(joint_xml(rng, r, j));
    }
    items.push("  <material name=\"grey\"><color rgba=\"0.5 0.5 0.5 1\"/></material>".into());
    items.push("  <!-- a comment with markup: <link name=\"ghost\"><inertial><mass value=\"7\"/></inertial></link> -->".into());
    items.push(
        "  <gazebo><plugin name=\"control\" filename=\"libgazebo_ros_control.so\"><robotNamespace>/r</robotNamespace><joint>j0</joint></plugin></gazebo>"
            .into(),
    );
    for (k, l) in r.links.iter().enumerate().step_by(3) {
        items.push(format!(
            "  <gazebo reference=\"{}\"><material>Gazebo/Orange</material><mu1>0.2</mu1></gazebo>",
            l.name
        ));
        let j = &r.joints[k % r.joints.len()];
        items.push(format!(
            "  <transmission name=\"t{k}\"><type>transmission_interface/SimpleTransmission</type><joint name=\"{}\"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint><actuator name=\"m{k}\"><mechanicalReduction>{}</mechanicalReduction></actuator></transmission>",
            j.name,
            k + 1
        ));
    }
    shuffle(rng, &mut items);
    format!(
        "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<!-- generated by urdf_properties.rs -->\n<robot name=\"{}\" xmlns:xacro=\"http://www.ros.org/wiki/xacro\">\n{}\n</robot>\n",
        r.name,
        items.join("\n")
    )
}

// ---------------------------------------------------------------------------------------
// The test's own kinematics and dynamics: every link its own body, URDF semantics as read
// from the text (origin, then the motion about/along the normalised axis)
// ---------------------------------------------------------------------------------------

/// A rigid transform (rotation, translation) of the test's own.
#[derive(Debug, Clone, Copy)]
struct P {
    r: Matrix3<f64>,
    p: Vector3<f64>,
}

impl P {
    const I: P = P {
        r: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        p: Vector3::new(0.0, 0.0, 0.0),
    };
    fn urdf(xyz: &[f64; 3], rpy: &[f64; 3]) -> P {
        P {
            // nalgebra: R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention.
            r: Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner(),
            p: Vector3::new(xyz[0], xyz[1], xyz[2]),
        }
    }
    fn mul(&self, o: &P) -> P {
        P {
            r: self.r * o.r,
            p: self.p + self.r * o.p,
        }
    }
    fn inv(&self) -> P {
        P {
            r: self.r.transpose(),
            p: -(self.r.transpose() * self.p),
        }
    }
    fn random(rng: &mut TestRng, reach: f64) -> P {
        let q = rng.quat();
        let u = nalgebra::UnitQuaternion::from_quaternion(q);
        P {
            r: u.to_rotation_matrix().into_inner(),
            p: rng.vec3(reach),
        }
    }
    fn frame(&self) -> Frame {
        Frame::new(self.r, self.p)
    }
    fn of(f: &Frame) -> P {
        P { r: f.rot, p: f.pos }
    }
}

fn unit_axis(j: &JointDesc) -> Vector3<f64> {
    let a = j.axis.unwrap_or([1.0, 0.0, 0.0]);
    Vector3::new(a[0], a[1], a[2]).normalize()
}

/// World poses of every link and joint frame at `q` (locked joints at their values, other
/// joints off the arm at 0), with, per link, which arm joints move it.
struct Fk {
    link: Vec<P>,
    /// World pose of each joint frame (parent link pose * origin).
    joint: Vec<P>,
    moved_by: Vec<Vec<bool>>,
}

fn fk(r: &Robot, q: &[f64], base: &P) -> Fk {
    let n = r.n();
    let mut rel = vec![P::I; r.links.len()];
    let mut jrel = vec![P::I; r.joints.len()];
    let mut moved_by = vec![vec![false; n]; r.links.len()];
    for (jk, j) in r.joints.iter().enumerate() {
        let arm_k = r.arm.iter().position(|&a| a == jk);
        let value = match arm_k {
            Some(k) => q[k],
            None => r.locked.get(&j.name).copied().unwrap_or(0.0),
        };
        let axis = unit_axis(j);
        let motion = match j.kind {
            Kind::Revolute | Kind::Continuous => P {
                r: Rotation3::from_axis_angle(&Unit::new_normalize(axis), value).into_inner(),
                p: Vector3::zeros(),
            },
            Kind::Prismatic => P {
                r: Matrix3::identity(),
                p: axis * value,
            },
            Kind::Fixed => P::I,
        };
        jrel[jk] = rel[j.parent].mul(&P::urdf(&j.xyz, &j.rpy));
        rel[j.child] = jrel[jk].mul(&motion);
        let mut m = moved_by[j.parent].clone();
        if let Some(k) = arm_k {
            m[k] = true;
        }
        moved_by[j.child] = m;
    }
    let to_world = base.mul(&rel[r.link_id(&r.base_link)].inv());
    Fk {
        link: rel.iter().map(|x| to_world.mul(x)).collect(),
        joint: jrel.iter().map(|x| to_world.mul(x)).collect(),
        moved_by,
    }
}

/// The test's own dynamics of one state.
struct Indep {
    mass: DMatrix<f64>,
    gravity: Vec<f64>,
    /// 6 x n, rows [linear; angular].
    jacobian: DMatrix<f64>,
    tool: P,
    /// Potential energy of the moving links [J].
    potential: f64,
}

/// M = sum over links of m Jv^T Jv + Jw^T I Jw, g = -sum m Jv^T gravity, from the link
/// Jacobians of [`fk`]: no body merging, no rotated frames, no recursion.
fn independent(r: &Robot, q: &[f64], base: &P, tool: &P) -> Indep {
    let n = r.n();
    let f = fk(r, q, base);
    let mut mass = DMatrix::zeros(n, n);
    let mut gravity = vec![0.0; n];
    let mut potential = 0.0;
    let g = Vector3::new(GRAVITY.x, GRAVITY.y, GRAVITY.z);
    let axes: Vec<(Vector3<f64>, Vector3<f64>)> = r
        .arm
        .iter()
        .map(|&jk| (f.joint[jk].r * unit_axis(&r.joints[jk]), f.joint[jk].p))
        .collect();
    for (l, link) in r.links.iter().enumerate() {
        let Some(i) = &link.inertial else { continue };
        if !f.moved_by[l].iter().any(|&m| m) {
            continue;
        }
        let frame = f.link[l].mul(&P::urdf(&i.xyz, &i.rpy));
        let c = frame.p;
        let [ixx, ixy, ixz, iyy, iyz, izz] = i.inertia;
        let inertia = frame.r
            * Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz)
            * frame.r.transpose();
        let mut jv = DMatrix::zeros(3, n);
        let mut jw = DMatrix::zeros(3, n);
        for k in 0..n {
            if !f.moved_by[l][k] {
                continue;
            }
            let (z, o) = axes[k];
            if r.arm_joint(k).kind == Kind::Prismatic {
                jv.set_column(k, &z);
            } else {
                jv.set_column(k, &z.cross(&(c - o)));
                jw.set_column(k, &z);
            }
        }
        let iw = DMatrix::from_column_slice(3, 3, inertia.as_slice());
        mass += jv.transpose() * &jv * i.mass + jw.transpose() * iw * &jw;
        let gj = jv.transpose() * DMatrix::from_column_slice(3, 1, g.as_slice());
        for k in 0..n {
            gravity[k] -= i.mass * gj[k];
        }
        potential -= i.mass * g.dot(&c);
    }
    let t = f.link[r.link_id(&r.tip_link)].mul(tool);
    let mut jacobian = DMatrix::zeros(6, n);
    for k in 0..n {
        let (z, o) = axes[k];
        let (lin, ang) = if r.arm_joint(k).kind == Kind::Prismatic {
            (z, Vector3::zeros())
        } else {
            (z.cross(&(t.p - o)), z)
        };
        for a in 0..3 {
            jacobian[(a, k)] = lin[a];
            jacobian[(a + 3, k)] = ang[a];
        }
    }
    Indep {
        mass,
        gravity,
        jacobian,
        tool: t,
        potential,
    }
}

/// `C(q, qd) qd` from the test's M by the Christoffel formula,
/// `Mdot qd - 1/2 d/dq (qd^T M qd)`, both derivatives by central differences.
fn coriolis_from_mass(r: &Robot, q: &[f64], qd: &[f64], base: &P, tool: &P) -> Vec<f64> {
    let n = r.n();
    let h = FD_STEP;
    let shifted = |dir: &[f64], s: f64| -> DMatrix<f64> {
        let qs: Vec<f64> = q.iter().zip(dir).map(|(a, b)| a + s * b).collect();
        independent(r, &qs, base, tool).mass
    };
    let qdv = DMatrix::from_column_slice(n, 1, qd);
    let mdot = (shifted(qd, h) - shifted(qd, -h)) / (2.0 * h);
    let mut c: Vec<f64> = (mdot * &qdv).as_slice().to_vec();
    for i in 0..n {
        let mut e = vec![0.0; n];
        e[i] = 1.0;
        let dm = (shifted(&e, h) - shifted(&e, -h)) / (2.0 * h);
        c[i] -= 0.5 * (qdv.transpose() * dm * &qdv)[(0, 0)];
    }
    c
}

// ---------------------------------------------------------------------------------------
// The library's quantities
// ---------------------------------------------------------------------------------------

fn kin_at(model: &ArmModel, q: &[f64]) -> ArmKinematics {
    let mut kin = ArmKinematics::default();
    forward_kinematics(model, &jvec(q), &mut kin);
    kin
}

fn block(m: &JMat, n: usize) -> Vec<f64> {
    // Row-major n x n.
    (0..n * n).map(|k| m[(k / n, k % n)]).collect()
}

fn jac_rows(j: &Jac, n: usize) -> Vec<f64> {
    (0..6 * n).map(|k| j[(k / n, k % n)]).collect()
}

fn dmat_rows(m: &DMatrix<f64>) -> Vec<f64> {
    let (r, c) = m.shape();
    (0..r * c).map(|k| m[(k / c, k % c)]).collect()
}

fn pose_values(p: &P) -> Vec<f64> {
    let mut v = p.p.as_slice().to_vec();
    v.extend_from_slice(p.r.as_slice());
    v
}

/// The library's dynamics at one state.
struct LibState {
    mass: Vec<f64>,
    gravity: Vec<f64>,
    coriolis: Vec<f64>,
    jacobian: Vec<f64>,
    jdot_qd: Vec<f64>,
    tool: Vec<f64>,
    rnea: Vec<f64>,
}

fn lib_state(model: &ArmModel, q: &[f64], qd: &[f64], qdd: &[f64]) -> LibState {
    let n = model.n;
    let kin = kin_at(model, q);
    let (cqd, jdot) = rnea(model, &kin, &jvec(qd), &JVec::zeros(), &Vec3::zeros());
    let tau = rnea(model, &kin, &jvec(qd), &jvec(qdd), &GRAVITY).0;
    LibState {
        mass: block(&mass_matrix(model, &kin), n),
        gravity: gravity_torque(model, &kin, &GRAVITY, &JVec::repeat(1.0)).as_slice()[..n].to_vec(),
        coriolis: cqd.as_slice()[..n].to_vec(),
        jacobian: jac_rows(&kin.jacobian, n),
        jdot_qd: jdot.as_slice().to_vec(),
        tool: pose_values(&P::of(&kin.tool)),
        rnea: tau.as_slice()[..n].to_vec(),
    }
}

fn parse_chain(r: &Robot, text: &str, base: &P, tool: &P) -> UrdfArm {
    let robot = UrdfRobot::parse(text).unwrap_or_else(|e| panic!("{}: {e}\n{text}", r.name));
    robot
        .chain(
            &ChainSpec {
                base_link: Some(&r.base_link),
                tip_link: &r.tip_link,
                locked_joints: &r.locked,
            },
            base.frame(),
            tool.frame(),
        )
        .unwrap_or_else(|e| panic!("{}: {e:?}", r.name))
}

/// A random state: revolute angles in [-pi, pi], prismatic positions in [-0.3, 0.3] m,
/// velocities and accelerations of order 1.
fn random_state(rng: &mut TestRng, r: &Robot) -> [Vec<f64>; 3] {
    let n = r.n();
    let q = (0..n)
        .map(|k| {
            if r.arm_joint(k).kind == Kind::Prismatic {
                rng.uniform(-0.3, 0.3)
            } else {
                rng.uniform(-PI, PI)
            }
        })
        .collect();
    let qd = (0..n).map(|_| rng.uniform(-1.5, 1.5)).collect();
    let qdd = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
    [q, qd, qdd]
}

/// What the library read from the document besides the dynamics: the arm's joints, their
/// types, limits (none for continuous joints), effort limits and damping.
fn check_metadata(r: &Robot, arm: &UrdfArm) {
    let m = &arm.model;
    let n = r.n();
    assert_eq!(m.n, n, "{}: n", r.name);
    let names: Vec<&str> = r.arm.iter().map(|&j| r.joints[j].name.as_str()).collect();
    assert_eq!(m.joint_names, names, "{}: joint names", r.name);
    let mut any_effort = false;
    for k in 0..n {
        let j = r.arm_joint(k);
        let prismatic = j.kind == Kind::Prismatic;
        assert_eq!(
            m.joints[k].kind.as_str(),
            if prismatic { "prismatic" } else { "revolute" },
            "{}: joint {k} type",
            r.name
        );
        let limits = if j.kind == Kind::Continuous {
            None
        } else {
            j.limits
        };
        assert_eq!(m.joints[k].limits, limits, "{}: joint {k} limits", r.name);
        assert_eq!(
            arm.damping[k],
            j.damping.unwrap_or(0.0),
            "{}: damping",
            r.name
        );
        assert_eq!(
            m.friction[k],
            j.damping.unwrap_or(0.0),
            "{}: friction",
            r.name
        );
        any_effort |= j.effort.is_some();
    }
    match &m.torque_limits {
        None => assert!(!any_effort, "{}: effort limits lost", r.name),
        Some(t) => {
            assert!(any_effort, "{}: effort limits invented", r.name);
            for k in 0..n {
                assert_eq!(
                    t[k],
                    r.arm_joint(k).effort.unwrap_or(f64::INFINITY),
                    "{}: effort {k}",
                    r.name
                );
            }
        }
    }
}

/// Every check of one state of a URDF arm against the test's own model and the library's
/// identities.
fn check_state(
    r: &Robot,
    model: &ArmModel,
    base: &P,
    tool: &P,
    x: &[Vec<f64>; 3],
    ctx: &str,
    w: &mut Worst,
) {
    let n = r.n();
    let [q, qd, qdd] = x;
    let lib = lib_state(model, q, qd, qdd);
    let ind = independent(r, q, base, tool);
    // (a) M symmetric positive definite.
    let mt: Vec<f64> = (0..n * n).map(|k| lib.mass[(k % n) * n + k / n]).collect();
    w.check("M symmetric", ctx, &lib.mass, &mt, SYMMETRY_TOL);
    let mm = DMatrix::from_row_slice(n, n, &lib.mass);
    let eig = mm.clone().symmetric_eigen().eigenvalues;
    assert!(
        mm.clone().cholesky().is_some() && eig.min() > 0.0,
        "{ctx}: M is not positive definite: eigenvalues {eig:?}"
    );
    // (b) M, g, tool pose, J against the independent evaluation.
    w.check(
        "M vs independent",
        ctx,
        &lib.mass,
        &dmat_rows(&ind.mass),
        EXACT_TOL,
    );
    w.check(
        "g vs independent",
        ctx,
        &lib.gravity,
        &ind.gravity,
        EXACT_TOL,
    );
    w.check(
        "tool pose vs independent",
        ctx,
        &lib.tool,
        &pose_values(&ind.tool),
        EXACT_TOL,
    );
    w.check(
        "J vs independent",
        ctx,
        &lib.jacobian,
        &dmat_rows(&ind.jacobian),
        EXACT_TOL,
    );
    let kin = kin_at(model, q);
    let u = potential_energy(model, &kin, &GRAVITY, &JVec::repeat(1.0));
    w.check("U vs independent", ctx, &[u], &[ind.potential], EXACT_TOL);
    // C qd against the Christoffel formula on the independent M.
    let c = coriolis_from_mass(r, q, qd, base, tool);
    w.check(
        "C qd vs Christoffel(M independent)",
        ctx,
        &lib.coriolis,
        &c,
        FD_TOL,
    );
    // (c) RNEA = M qdd + C qd + g.
    let mut sum = vec![0.0; n];
    for i in 0..n {
        sum[i] = lib.coriolis[i] + lib.gravity[i];
        for k in 0..n {
            sum[i] += lib.mass[i * n + k] * qdd[k];
        }
    }
    w.check("RNEA = M qdd + C qd + g", ctx, &lib.rnea, &sum, EXACT_TOL);
    // g = dU/dq, (d) J = d(tool pose)/dq, Jdot qd = d/dt (J qd) along qd.
    let h = FD_STEP;
    let mut grad = vec![0.0; n];
    let mut jfd = vec![0.0; 6 * n];
    for k in 0..n {
        let (mut qp, mut qm) = (q.clone(), q.clone());
        qp[k] += h;
        qm[k] -= h;
        let (kp, km) = (kin_at(model, &qp), kin_at(model, &qm));
        let ones = JVec::repeat(1.0);
        grad[k] = (potential_energy(model, &kp, &GRAVITY, &ones)
            - potential_energy(model, &km, &GRAVITY, &ones))
            / (2.0 * h);
        let dp = (kp.tool.pos - km.tool.pos) / (2.0 * h);
        let dr = (kp.tool.rot - km.tool.rot) / (2.0 * h);
        let s = dr * kin.tool.rot.transpose();
        let omega = Vec3::new(
            s[(2, 1)] - s[(1, 2)],
            s[(0, 2)] - s[(2, 0)],
            s[(1, 0)] - s[(0, 1)],
        ) * 0.5;
        for a in 0..3 {
            jfd[a * n + k] = dp[a];
            jfd[(a + 3) * n + k] = omega[a];
        }
    }
    w.check(
        "g = dU/dq (central differences)",
        ctx,
        &lib.gravity,
        &grad,
        FD_TOL,
    );
    w.check(
        "J = d tool/dq (central differences)",
        ctx,
        &lib.jacobian,
        &jfd,
        FD_TOL,
    );
    let along = |s: f64| -> Vec<f64> {
        let qs: Vec<f64> = q.iter().zip(qd).map(|(a, b)| a + s * b).collect();
        let j = independent(r, &qs, base, tool).jacobian;
        (j * DMatrix::from_column_slice(n, 1, qd))
            .as_slice()
            .to_vec()
    };
    let jdot: Vec<f64> = along(h)
        .iter()
        .zip(along(-h))
        .map(|(a, b)| (a - b) / (2.0 * h))
        .collect();
    w.check(
        "Jdot qd vs d/dt (J qd) (central differences)",
        ctx,
        &lib.jdot_qd,
        &jdot,
        FD_TOL,
    );
}

fn random_robots(rigid_between: bool, test: &str) {
    let mut w = Worst::default();
    for seed in 0..40u64 {
        let r = random_robot(1000 + seed, rigid_between);
        let text = urdf_text(&r, seed);
        let mut rng = TestRng::new(77 + seed);
        let base = P::random(&mut rng, 1.0);
        let tool = P::random(&mut rng, 0.2);
        let arm = parse_chain(&r, &text, &base, &tool);
        check_metadata(&r, &arm);
        for s in 0..3 {
            let x = random_state(&mut rng, &r);
            let ctx = format!("{} (n = {}) state {s}", r.name, r.n());
            check_state(&r, &arm.model, &base, &tool, &x, &ctx, &mut w);
        }
    }
    w.print(test);
}

#[test]
fn random_urdf_chains_match_an_independent_model_and_the_dynamics_identities() {
    random_robots(false, "random URDF chains");
}

/// As above, with fixed joints (spacer links) and locked chain joints also between moving
/// joints (SPEC §9: "fixed joints on it merge links"; "a chain joint may itself be locked").
#[test]
fn random_urdf_chains_with_fixed_and_locked_joints_between_moving_joints() {
    random_robots(
        true,
        "random URDF chains, rigid joints between moving joints",
    );
}

// ---------------------------------------------------------------------------------------
// The same chain as DH and as URDF
// ---------------------------------------------------------------------------------------

fn dh_a(j: &JointSpec) -> P {
    // Tz(d) Tx(a) Rx(alpha).
    P::urdf(&[j.a, 0.0, j.d], &[j.alpha, 0.0, 0.0])
}

fn rpy_of(m: &Matrix3<f64>) -> [f64; 3] {
    let (r, p, y) = Rotation3::from_matrix_unchecked(*m).euler_angles();
    [r, p, y]
}

/// The URDF of a DH robot. DH joint j is `Rz(offset_j) M_j(q) A_j` with the motion
/// `M_j = Rz(q)` (revolute) or `Tz(q)` (prismatic) and `A_j = Tz(d_j) Tx(a_j) Rx(alpha_j)`.
/// URDF link `l{j+1}` is DH frame j+1 times `A_j^-1` (the frame right after the motion), so
/// joint j's origin is `A_{j-1} Rz(offset_j)` with axis z, DH link j's inertial frame sits
/// at `A_j` in it, and the flange (DH frame n, where the tool is given) hangs from the last
/// link on a fixed joint with origin `A_{n-1}`.
fn robot_from_dh(spec: &RobotSpec) -> Robot {
    let mut r = Robot {
        name: "from_dh".into(),
        base_link: "l0".into(),
        tip_link: "flange".into(),
        ..Robot::default()
    };
    let mut cur = r.root(link("l0", None));
    let mut prev = P::I;
    for (j, (js, ls)) in spec.joints.iter().zip(&spec.links).enumerate() {
        let o = prev.mul(&P::urdf(&[0.0; 3], &[0.0, 0.0, js.offset]));
        let kind = if js.joint_type == "prismatic" {
            Kind::Prismatic
        } else {
            Kind::Revolute
        };
        let mut jd = joint(
            &format!("dh{}", j + 1),
            kind,
            o.p.into(),
            rpy_of(&o.r),
            Some([0.0, 0.0, 1.0]),
        );
        jd.limits = js.qlim;
        let a = dh_a(js);
        let c = a.p + a.r * Vector3::from(ls.com);
        let i = &ls.inertia_about_com;
        let inertial = Inertial {
            mass: ls.mass,
            xyz: c.into(),
            rpy: [js.alpha, 0.0, 0.0],
            inertia: [i[0][0], i[0][1], i[0][2], i[1][1], i[1][2], i[2][2]],
        };
        let (jk, l) = r.attach(cur, jd, link(&format!("l{}", j + 1), Some(inertial)));
        r.arm.push(jk);
        cur = l;
        prev = a;
    }
    r.attach(
        cur,
        joint(
            "flange_joint",
            Kind::Fixed,
            prev.p.into(),
            rpy_of(&prev.r),
            None,
        ),
        link("flange", None),
    );
    r
}

/// A random DH robot: 6 to 8 joints (sometimes one prismatic), random a, d, alpha, offset,
/// masses 0.1..5 kg (the first link sometimes massless with an inertia about its axis, as
/// the PUMA's), centres of mass and valid inertias.
fn random_dh(seed: u64) -> RobotSpec {
    let mut rng = TestRng::new(seed);
    let rng = &mut rng;
    let n = 6 + pick(rng, 3);
    let prismatic = chance(rng, 0.5).then(|| pick(rng, n));
    let joints = (0..n)
        .map(|j| JointSpec {
            index: Some(j as u32 + 1),
            joint_type: if prismatic == Some(j) {
                "prismatic"
            } else {
                "revolute"
            }
            .into(),
            a: rng.uniform(-0.4, 0.4),
            d: rng.uniform(-0.4, 0.4),
            alpha: rng.uniform(-PI, PI),
            offset: rng.uniform(-PI, PI),
            qlim: None,
        })
        .collect();
    let links = (0..n)
        .map(|j| {
            let massless = j == 0 && chance(rng, 0.5);
            let mass = if massless { 0.0 } else { rng.uniform(0.1, 5.0) };
            let i = random_inertia(rng, if massless { 1.0 } else { mass });
            LinkSpec {
                index: Some(j as u32 + 1),
                mass,
                com: if massless { [0.0; 3] } else { r3(rng, 0.2) },
                inertia_about_com: [
                    [i[(0, 0)], i[(0, 1)], i[(0, 2)]],
                    [i[(1, 0)], i[(1, 1)], i[(1, 2)]],
                    [i[(2, 0)], i[(2, 1)], i[(2, 2)]],
                ],
            }
        })
        .collect();
    RobotSpec {
        name: Some(format!("dh{seed}")),
        joints,
        links,
        ..RobotSpec::default()
    }
}

/// Compares the DH path and the URDF path of one DH robot at `states` random states, each
/// with its own random base and tool poses; also the URDF path against the independent
/// model.
fn dh_equals_urdf(spec: &RobotSpec, seed: u64, states: usize, w: &mut Worst) {
    let r = robot_from_dh(spec);
    let text = urdf_text(&r, seed);
    let robot = UrdfRobot::parse(&text).unwrap();
    let mut rng = TestRng::new(seed + 5);
    for s in 0..states {
        let base = P::random(&mut rng, 1.0);
        let tool = P::random(&mut rng, 0.2);
        let dh_model = dh::from_robot(spec, base.frame(), tool.frame(), "").unwrap();
        let urdf = robot
            .chain(
                &ChainSpec {
                    base_link: Some("l0"),
                    tip_link: "flange",
                    locked_joints: &BTreeMap::new(),
                },
                base.frame(),
                tool.frame(),
            )
            .unwrap()
            .model;
        assert_eq!(urdf.n, dh_model.n);
        for k in 0..urdf.n {
            assert_eq!(urdf.joints[k].kind, dh_model.joints[k].kind);
            assert_eq!(urdf.joints[k].limits, dh_model.joints[k].limits);
        }
        let x = random_state(&mut rng, &r);
        let ctx = format!(
            "{} (n = {}) state {s}",
            spec.name.as_deref().unwrap_or("?"),
            r.n()
        );
        let (a, b) = (
            lib_state(&urdf, &x[0], &x[1], &x[2]),
            lib_state(&dh_model, &x[0], &x[1], &x[2]),
        );
        w.check("M: URDF vs DH", &ctx, &a.mass, &b.mass, EXACT_TOL);
        w.check("g: URDF vs DH", &ctx, &a.gravity, &b.gravity, EXACT_TOL);
        w.check(
            "C qd: URDF vs DH",
            &ctx,
            &a.coriolis,
            &b.coriolis,
            EXACT_TOL,
        );
        w.check("J: URDF vs DH", &ctx, &a.jacobian, &b.jacobian, EXACT_TOL);
        w.check(
            "Jdot qd: URDF vs DH",
            &ctx,
            &a.jdot_qd,
            &b.jdot_qd,
            EXACT_TOL,
        );
        w.check("tool pose: URDF vs DH", &ctx, &a.tool, &b.tool, EXACT_TOL);
        w.check("RNEA: URDF vs DH", &ctx, &a.rnea, &b.rnea, EXACT_TOL);
        let ind = independent(&r, &x[0], &base, &tool);
        w.check(
            "M: DH vs independent",
            &ctx,
            &b.mass,
            &dmat_rows(&ind.mass),
            EXACT_TOL,
        );
    }
}

#[test]
fn random_dh_robots_written_as_urdf_have_the_same_dynamics() {
    let mut w = Worst::default();
    for seed in 0..30 {
        dh_equals_urdf(&random_dh(500 + seed), seed, 4, &mut w);
    }
    w.print("DH vs URDF");
}

#[test]
fn the_puma560_written_as_urdf_has_the_same_dynamics_as_its_dh_table() {
    let mut w = Worst::default();
    dh_equals_urdf(&builtin::puma560_spec(), 560, 20, &mut w);
    w.print("PUMA 560 DH vs URDF");
}

// ---------------------------------------------------------------------------------------
// Energy of the passive closed chain of two random URDF arms
// ---------------------------------------------------------------------------------------

fn wire_pose(p: &P) -> Pose {
    let q = nalgebra::UnitQuaternion::from_matrix(&p.r);
    Pose {
        position: p.p.into(),
        orientation: coopsim_api::Quat {
            w: q.w,
            x: q.i,
            y: q.j,
            z: q.k,
        },
    }
}

/// The pose a wire pose stands for (as the library reads it).
fn from_wire(p: &Pose) -> P {
    P::of(&frame_from_wire(p))
}

fn urdf_model(r: &Robot, text: String) -> ArmModelSpec {
    ArmModelSpec::Urdf(Box::new(UrdfModelSpec {
        urdf: Some(text),
        base_link: Some(r.base_link.clone()),
        tip_link: Some(r.tip_link.clone()),
        locked_joints: Some(r.locked.clone()),
        ..UrdfModelSpec::default()
    }))
}

/// Two random URDF arms holding an object whose initial pose is reachable by construction:
/// arm 1 at a random configuration fixes the object's pose; arm 2's base is placed so that
/// a random configuration of arm 2 reaches its grasp. `q0` is left to the library's inverse
/// kinematics, started near (not at) those configurations.
fn closed_chain_scenario(seed: u64, dt: f64) -> Scenario {
    let robots = [
        random_robot(2000 + seed, false),
        random_robot(3000 + seed, false),
    ];
    let texts = [urdf_text(&robots[0], seed), urdf_text(&robots[1], seed + 1)];
    let mut rng = TestRng::new(4000 + seed);
    let tools = [P::random(&mut rng, 0.1), P::random(&mut rng, 0.1)];
    let grasps = [P::random(&mut rng, 0.15), P::random(&mut rng, 0.15)];
    let mut s = preset("panda_pair");
    // Configurations inside the joint ranges (the inverse kinematics refuses solutions
    // within 0.02 of a limit).
    let q: Vec<Vec<f64>> = robots
        .iter()
        .map(|r| {
            (0..r.n())
                .map(|k| {
                    let j = r.arm_joint(k);
                    match (j.kind, j.limits) {
                        (Kind::Continuous, _) | (_, None) => rng.uniform(-PI, PI),
                        (_, Some([lo, hi])) => rng.uniform(0.7 * lo, 0.7 * hi),
                    }
                })
                .collect()
        })
        .collect();
    // Arm 1 at the world origin, turned at random.
    let base1 = P {
        p: Vector3::zeros(),
        ..P::random(&mut rng, 0.0)
    };
    let wire = |p: &P| wire_pose(p);
    s.arms[0].base = wire(&base1);
    s.arms[0].tool = wire(&tools[0]);
    s.arms[1].tool = wire(&tools[1]);
    s.object.grasps = [wire(&grasps[0]), wire(&grasps[1])];
    // Everything as the library will read it (wire quaternions normalised).
    let [b1, t1, t2, g1, g2] = [
        &s.arms[0].base,
        &s.arms[0].tool,
        &s.arms[1].tool,
        &s.object.grasps[0],
        &s.object.grasps[1],
    ]
    .map(from_wire);
    let arm1 = parse_chain(&robots[0], &texts[0], &b1, &t1).model;
    let tool1 = P::of(&kin_at(&arm1, &q[0]).tool);
    let pose0 = tool1.mul(&g1.inv());
    s.object.pose0 = Some(wire(&pose0));
    let pose0 = from_wire(s.object.pose0.as_ref().unwrap());
    let arm2 = parse_chain(&robots[1], &texts[1], &P::I, &t2).model;
    let tool2_local = P::of(&kin_at(&arm2, &q[1]).tool);
    let base2 = pose0.mul(&g2).mul(&tool2_local.inv());
    s.arms[1].base = wire(&base2);
    for i in 0..2 {
        let n = robots[i].n();
        s.arms[i].model = urdf_model(&robots[i], texts[i].clone());
        s.arms[i].q0 = None;
        s.arms[i].qd0 = None;
        s.arms[i].q_seed = Some(q[i].iter().map(|v| v + rng.uniform(-0.05, 0.05)).collect());
        s.arms[i].friction = Some(vec![0.0; n]);
    }
    s.object.mass = 1.2;
    s.controller.law = ControlLaw::ZeroTorque;
    s.controller.kd = vec![1.0; robots[0].n() + robots[1].n()];
    s.controller.force_feedback = None;
    s.controller.gravity_compensation.link_mass_scale = None;
    s.sim.gravity = Some(GRAVITY.into());
    s.sim.integrator = Integrator::Rk4;
    s.sim.duration = 1.0;
    s.sim.dt = dt;
    s.sim.record_dt = 0.01;
    s
}

/// The closed chain of two random URDF arms (any number of joints, prismatic ones among
/// them, the run-time-size kernels) satisfies every block row of the KKT system at a moving
/// state, checked with explicit matrices: arm 1 carrying the object and the 6 x 6 Schur
/// complement of arm 2's grasp are an elimination of that system, not another model.
#[test]
fn kkt_of_two_random_urdf_arms_satisfies_every_block_equation() {
    let mut sizes = std::collections::BTreeSet::new();
    for seed in 0..6 {
        let s = closed_chain_scenario(seed, 0.001);
        let sim = coopsim_sim::Simulation::new(&s).unwrap_or_else(|e| panic!("seed {seed}: {e:?}"));
        let (q, qd) = moving_state_of(&sim, 40);
        assert!(qd.norm() > 1e-3, "seed {seed}: the state must be moving");
        let mut model = sim.model.clone();
        for arm in &mut model.arms {
            arm.friction = JVec::repeat(0.3);
        }
        model.stabilization.baumgarte_rate = 20.0;
        let tau = ChainVec::from_fn(|i, _| {
            if i < model.dofs() {
                ((i * 5 % 7) as f64 - 3.0) * 0.5
            } else {
                0.0
            }
        });
        check_kkt(&model, &q, &qd, &tau);
        sizes.insert(model.n());
    }
    assert!(
        sizes
            .iter()
            .any(|[a, b]| ![6, 7].contains(a) || ![6, 7].contains(b)),
        "the seeds should include an arm of another size than 6 or 7: {sizes:?}"
    );
}

/// Relative energy error |E(1 s) - E(0)| / max(1, |E(0)|) allowed after 1 s of passive
/// motion (the brief's bound).
const ENERGY_TOL: f64 = 1e-9;

/// The integration step of the energy test [s]. RK4's energy error scales with dt^4
/// (measured: 16x smaller per halving of dt). Over 8 random pairs the worst relative error
/// was 1.7e-6 at 1 ms, 1.1e-7 at 0.5 ms, 6.9e-9 at 0.25 ms (one pair above the bound; the
/// next worst 5.4e-10) and 4.3e-10 at 0.125 ms: the random arms' light distal links swing
/// at tens of rad/s under gravity, faster than the PUMA or Panda pairs.
const ENERGY_DT: f64 = 0.000125;

/// Below this relative error the energy error is near rounding (1e-14 per step over 8000
/// steps) and its ratio between two steps is not a fourth-order signature.
const ENERGY_ROUNDING_FLOOR: f64 = 1e-11;

fn energy_error(seed: u64, dt: f64) -> (f64, coopsim_api::SimResult) {
    let s = closed_chain_scenario(seed, dt);
    let sim = coopsim_sim::Simulation::new(&s).unwrap_or_else(|e| panic!("seed {seed}: {e:?}"));
    for a in &sim.arms {
        assert_eq!(a.q0_source, "inverse_kinematics", "seed {seed}");
    }
    let r = sim.run(&mut coopsim_sim::NoObserver).unwrap();
    let e = &r.summary.energy;
    let rel = (e.final_total - e.initial_total).abs() / e.initial_total.abs().max(1.0);
    (rel, r)
}

#[test]
fn passive_closed_chain_of_two_random_urdf_arms_conserves_energy() {
    // Seeds 0..6 include the fastest pair measured (seed 3).
    for seed in 0..6 {
        let (rel, r) = energy_error(seed, ENERGY_DT);
        let (rel2, _) = energy_error(seed, 2.0 * ENERGY_DT);
        let e = &r.summary.energy;
        let moved = r
            .series
            .iter()
            .map(|x| {
                x.q.iter()
                    .zip(&r.series[0].q)
                    .map(|(a, b)| (a - b).abs())
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        println!(
            "energy seed {seed}: E {} -> {}, relative error {rel:.3e} at dt {ENERGY_DT}, {rel2:.3e} at {}, moved {moved:.3} rad",
            e.initial_total,
            e.final_total,
            2.0 * ENERGY_DT
        );
        assert!(
            moved > 0.05,
            "seed {seed}: the passive chain must move: {moved}"
        );
        assert!(
            rel <= ENERGY_TOL,
            "seed {seed}: energy {} -> {} (relative {rel:e})",
            e.initial_total,
            e.final_total
        );
        // The error is RK4's truncation error (a modelling inconsistency, such as a C qd
        // that does not belong to M, would not shrink with dt): halving dt divides it by
        // about 16; at least 8 is required.
        if rel2 > ENERGY_ROUNDING_FLOOR {
            assert!(
                rel2 / rel >= 8.0,
                "seed {seed}: energy error {rel2:e} at 2 dt, {rel:e} at dt: not fourth order"
            );
        }
        assert_eq!(
            e.actuator_work, 0.0,
            "seed {seed}: zero torque does no work"
        );
        assert_eq!(e.friction_dissipated, 0.0, "seed {seed}: no friction");
    }
}

// ---------------------------------------------------------------------------------------
// Rigid joints between moving joints (regression tests: the merge walk once lost the
// chain's next joint below a fixed or locked chain joint)
// ---------------------------------------------------------------------------------------

/// Six 1 kg links on revolute joints and a 1 kg spacer on a fixed joint between the first
/// two: SPEC §9 merges the spacer into the first body (2 kg) and nothing else.
#[test]
fn a_fixed_joint_between_moving_joints_merges_only_the_links_before_the_next_joint() {
    let inertial = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    let mut t = String::from("<robot name=\"spacer\"><link name=\"base\"/>");
    for k in 0..6 {
        t += &format!("<link name=\"l{k}\">{inertial}</link>");
    }
    t += &format!("<link name=\"spacer\">{inertial}</link>");
    t += r#"<joint name="j0" type="revolute"><parent link="base"/><child link="l0"/><axis xyz="0 0 1"/></joint>"#;
    t += r#"<joint name="fix" type="fixed"><parent link="l0"/><child link="spacer"/><origin xyz="0 0 0.5"/></joint>"#;
    t += r#"<joint name="j1" type="revolute"><parent link="spacer"/><child link="l1"/><axis xyz="0 1 0"/></joint>"#;
    for k in 2..6 {
        t += &format!(
            r#"<joint name="j{k}" type="revolute"><parent link="l{}"/><child link="l{k}"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/></joint>"#,
            k - 1
        );
    }
    t += "</robot>";
    let arm = UrdfRobot::parse(&t)
        .unwrap()
        .chain(
            &ChainSpec {
                base_link: Some("base"),
                tip_link: "l5",
                locked_joints: &BTreeMap::new(),
            },
            Frame::IDENTITY,
            Frame::IDENTITY,
        )
        .unwrap();
    let masses: Vec<f64> = arm.model.bodies[..6].iter().map(|b| b.mass).collect();
    assert_eq!(masses, [2.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
    let coopsim_sim::model::ArmSource::Urdf { body_links } = &arm.model.source else {
        panic!("a URDF arm")
    };
    assert_eq!(body_links[0], ["l0", "spacer"]);
}

/// SPEC §9: "a chain joint may itself be locked (it then adds no DOF)". The Panda with
/// joint 3 locked at 0.4 is the 7-joint Panda at q3 = 0.4 without joint 3: its M, g and J
/// are the 7-joint ones with joint 3's rows and columns deleted.
#[test]
fn locking_a_middle_panda_joint_removes_its_rows_and_columns() {
    let robot = UrdfRobot::parse(builtin::PANDA_URDF).unwrap();
    let mut locked: BTreeMap<String, f64> = builtin::PANDA
        .locked_joints
        .iter()
        .map(|(k, v)| (k.to_string(), *v))
        .collect();
    let chain = |locked: &BTreeMap<String, f64>| {
        robot
            .chain(
                &ChainSpec {
                    base_link: Some("panda_link0"),
                    tip_link: "panda_hand",
                    locked_joints: locked,
                },
                Frame::IDENTITY,
                Frame::IDENTITY,
            )
            .unwrap()
            .model
    };
    let full = chain(&locked);
    locked.insert("panda_joint3".into(), 0.4);
    let six = chain(&locked);
    assert_eq!(six.n, 6);
    let keep = [0, 1, 3, 4, 5, 6];
    let mut rng = TestRng::new(33);
    let mut w = Worst::default();
    for s in 0..5 {
        let mut q7: Vec<f64> = (0..7).map(|_| rng.uniform(-2.0, 2.0)).collect();
        q7[2] = 0.4;
        let mut qd7: Vec<f64> = (0..7).map(|_| rng.uniform(-1.0, 1.0)).collect();
        qd7[2] = 0.0;
        let q6: Vec<f64> = keep.iter().map(|&k| q7[k]).collect();
        let qd6: Vec<f64> = keep.iter().map(|&k| qd7[k]).collect();
        let (a, b) = (
            lib_state(&six, &q6, &qd6, &[0.0; 6]),
            lib_state(&full, &q7, &qd7, &[0.0; 7]),
        );
        let ctx = format!("panda, joint 3 locked, state {s}");
        let m7: Vec<f64> = keep
            .iter()
            .flat_map(|&i| keep.iter().map(move |&j| (i, j)))
            .map(|(i, j)| b.mass[i * 7 + j])
            .collect();
        let pick = |v: &[f64]| keep.iter().map(|&k| v[k]).collect::<Vec<f64>>();
        let j7: Vec<f64> = (0..6)
            .flat_map(|r| keep.iter().map(move |&c| (r, c)))
            .map(|(r, c)| b.jacobian[r * 7 + c])
            .collect();
        w.check("tool pose", &ctx, &a.tool, &b.tool, EXACT_TOL);
        w.check("J", &ctx, &a.jacobian, &j7, EXACT_TOL);
        w.check("M", &ctx, &a.mass, &m7, EXACT_TOL);
        w.check("g", &ctx, &a.gravity, &pick(&b.gravity), EXACT_TOL);
        w.check("C qd", &ctx, &a.coriolis, &pick(&b.coriolis), EXACT_TOL);
    }
    w.print("panda joint 3 locked");
}
