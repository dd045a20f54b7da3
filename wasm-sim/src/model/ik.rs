//! Inverse kinematics for setting up a closed chain: given where the object starts and
//! where each tool grasps it, find each arm's configuration so that the chain closes at
//! t = 0.
//!
//! Damped least squares (Levenberg-Marquardt) on the SE(3) error of the tool frame,
//! `e = [p* - p; rotation vector of R* R^T]` in world axes, from a seed configuration. For
//! a redundant arm the self-motion is then resolved toward the seed by gradient
//! projection, `dq = J^+ e + (I - J^+ J) (q_seed - q) / 2`, so the solution is the one
//! nearest the seed on its self-motion manifold (locally).
//!
//! Joint limits are part of the solve: every iterate stays in the joint box (the ranges
//! less [`IK_LIMIT_MARGIN`]) by an active set and projection, continuous joints are
//! wrapped to within pi of the seed, and when a start ends at a limit, or singular, the
//! next is tried (the given seeds, half turns of the continuous joints, starts drawn in
//! the box) before giving up.

use crate::dynamics::arm::{ArmKinematics, forward_kinematics};
use crate::dynamics::cholesky::Cholesky;
use crate::dynamics::spatial::*;
use crate::model::ArmModel;

/// The tool pose is reached when both errors are below this [m, rad]: the closed chain
/// then starts with a drift a millionth of the grasp check's tolerance.
pub const IK_TOLERANCE: f64 = 1e-12;
/// Most iterations (each one forward kinematics and a 6 x 6 solve).
pub const IK_MAX_ITERATIONS: usize = 500;
/// A solution whose scaled Jacobian has a singular-value ratio below this is refused as
/// too close to a singularity (see [`singularity_measure`]).
pub const IK_SINGULARITY_TOLERANCE: f64 = 1e-3;
/// The solver keeps every joint at least this far inside its limits [rad, m].
pub const IK_LIMIT_MARGIN: f64 = 0.02;

/// The arm's length scale [m]: the sum of the distances between successive joint points
/// and the tool at `kin` (for revolute joints this does not depend on the configuration).
pub fn reach(model: &ArmModel, kin: &ArmKinematics) -> f64 {
    let mut l = 0.0;
    for j in 0..model.n {
        l += (kin.point[j + 1] - kin.point[j]).norm();
    }
    l + (kin.tool.pos - kin.point[model.n]).norm()
}

/// A scale-free distance to singularity: the ratio of the smallest to the largest
/// singular value of `diag(I/L, I) J`, the Jacobian with its linear rows divided by the
/// arm's length scale L ([`reach`]) so that metres and radians weigh alike. 0 at a
/// singularity, 1 for an isotropic arm.
pub fn singularity_measure(model: &ArmModel, kin: &ArmKinematics) -> f64 {
    let l = reach(model, kin).max(1e-9);
    let mut js = kin.jacobian;
    for r in 0..3 {
        for c in 0..model.n {
            js[(r, c)] /= l;
        }
    }
    // The singular values of J_s are the square roots of the eigenvalues of J_s J_s^T
    // (6 x 6 for any n; no allocation). Their ratio keeps about 4 digits down to 1e-6.
    let jjt: Mat6 = js * js.transpose();
    let e = jjt.symmetric_eigen().eigenvalues;
    let (min, max) = (e.min().max(0.0), e.max());
    if max > 0.0 { (min / max).sqrt() } else { 0.0 }
}

/// The SE(3) error that moves the tool to `target`, world axes [m, rad].
pub fn pose_error(tool: &Frame, target: &Frame) -> Vec6 {
    let rot = matrix_to_quat(&(target.rot * tool.rot.transpose()));
    vec6(&(target.pos - tool.pos), &rotation_vector(&rot))
}

/// Why no configuration was found.
#[derive(Debug, Clone, PartialEq)]
pub enum IkFailure {
    /// The target pose is out of reach inside the joint box: the closest pose found.
    Unreachable { position: f64, angle: f64 },
    /// The solution is at (near) a singularity.
    Singular { measure: f64 },
    /// The pose is reached only outside the joint box: joint `joint` at `q`, outside
    /// `limits` less [`IK_LIMIT_MARGIN`] (the worst joint of the best such configuration).
    JointLimit {
        joint: usize,
        q: f64,
        limits: [f64; 2],
    },
}

/// `J^T (J J^T + lambda I)^-1 e`, or `None` if the damped system is singular.
fn damped_step(jac: &Jac, e: &Vec6, n: usize, lambda: f64) -> Option<JVec> {
    let mut a = Mat6::zeros();
    for r in 0..6 {
        for c in 0..6 {
            let mut s = 0.0;
            for k in 0..n {
                s += jac[(r, k)] * jac[(c, k)];
            }
            a[(r, c)] = s;
        }
        a[(r, r)] += lambda;
    }
    let y = Cholesky::new(&a)?.solve(e);
    Some(jac_t_mul(jac, &y, n))
}

/// `(I - J^+ J) v` with `J^+ = J^T (J J^T)^-1`.
fn null_space(jac: &Jac, v: &JVec, n: usize) -> Option<JVec> {
    let jv = jac_mul(jac, v, n);
    let back = damped_step(jac, &jv, n, 0.0)?;
    Some(v - back)
}

fn weighted(e: &Vec6, l: f64) -> f64 {
    (lin(e) / l).norm_squared() + ang(e).norm_squared()
}

/// The joint box the solver keeps to: each limited joint's range shrunk by
/// [`IK_LIMIT_MARGIN`] on both sides (its middle if the range is narrower than that), and
/// (-inf, inf) for a joint without limits. The box of an unbounded attempt is all
/// (-inf, inf).
#[derive(Debug, Clone, Copy, PartialEq)]
struct JointBox {
    lo: JVec,
    hi: JVec,
}

impl JointBox {
    fn unbounded() -> Self {
        Self {
            lo: JVec::repeat(f64::NEG_INFINITY),
            hi: JVec::repeat(f64::INFINITY),
        }
    }

    fn of(model: &ArmModel) -> Self {
        let mut b = Self::unbounded();
        for j in 0..model.n {
            if let Some([lo, hi]) = model.joints[j].limits {
                let (l, h) = (lo + IK_LIMIT_MARGIN, hi - IK_LIMIT_MARGIN);
                if l <= h {
                    (b.lo[j], b.hi[j]) = (l, h);
                } else {
                    let mid = 0.5 * (lo + hi);
                    (b.lo[j], b.hi[j]) = (mid, mid);
                }
            }
        }
        b
    }

    /// The nearest point of the box (`max`/`min`, not `clamp`: no panic on any input, and
    /// a value inside stays bit for bit what it was).
    fn project(&self, q: &JVec, n: usize) -> JVec {
        let mut p = *q;
        for j in 0..n {
            p[j] = p[j].max(self.lo[j]).min(self.hi[j]);
        }
        p
    }

    /// True when `dq` moves joint `j`, which sits on a face of the box, further out.
    fn pushes_out(&self, q: &JVec, dq: &JVec, j: usize) -> bool {
        (q[j] <= self.lo[j] && dq[j] < 0.0) || (q[j] >= self.hi[j] && dq[j] > 0.0)
    }

    /// How far joint `j` at `q` is outside the box (0 inside).
    fn violation(&self, q: f64, j: usize) -> f64 {
        (self.lo[j] - q).max(q - self.hi[j]).max(0.0)
    }
}

/// Where one descent ended.
struct Attempt {
    q: JVec,
    kin: ArmKinematics,
    e: Vec6,
    /// Both errors below [`IK_TOLERANCE`] (or, after the last iteration, a thousand times
    /// that).
    reached: bool,
}

/// Damped least squares from `seed`, kept inside `bounds` by an active set: a joint on a
/// face of the box whose step would take it further out is held (its Jacobian column and
/// its part of the redundancy pull are zeroed) and the step recomputed, and every trial is
/// projected into the box. Inside the box (no joint on a face) the iteration is exactly the
/// unbounded one, so a solve that never touches a limit gives the same bits as before the
/// limits were part of it.
fn descend(model: &ArmModel, target: &Frame, seed: &JVec, bounds: &JointBox) -> Attempt {
    let n = model.n;
    let mut kin = ArmKinematics::default();
    let seed = bounds.project(seed, n);
    let mut q = seed;
    forward_kinematics(model, &q, &mut kin);
    let l = reach(model, &kin).max(1e-3);
    let mut e = pose_error(&kin.tool, target);
    let mut cost = weighted(&e, l);
    let mut lambda = 1e-2;
    let redundant = n > 6;
    let mut reached = false;
    for _ in 0..IK_MAX_ITERATIONS {
        let close = lin(&e).norm() < IK_TOLERANCE && ang(&e).norm() < IK_TOLERANCE;
        // Scale the linear rows so that the damping weighs metres and radians alike.
        let mut js = kin.jacobian;
        let mut es = e;
        for r in 0..3 {
            for c in 0..n {
                js[(r, c)] /= l;
            }
            es[r] /= l;
        }
        let mut held = [false; MAX_JOINTS];
        let mut jac = kin.jacobian;
        let mut accepted = false;
        'damping: for _ in 0..20 {
            let damping = if close { 0.0 } else { lambda };
            // The active set: hold the joints that the step (and pull) would push out of
            // the box, and recompute; at most n rounds, usually none.
            let (step, pull) = loop {
                let Some(step) = damped_step(&js, &es, n, damping) else {
                    lambda *= 10.0;
                    continue 'damping;
                };
                let pull = if redundant && close {
                    let mut v = (seed - q) * 0.5;
                    for j in 0..n {
                        if held[j] {
                            v[j] = 0.0;
                        }
                    }
                    null_space(&jac, &v, n).unwrap_or_else(JVec::zeros)
                } else {
                    JVec::zeros()
                };
                let mut more = false;
                for j in 0..n {
                    if !held[j] && bounds.pushes_out(&q, &(step + pull), j) {
                        held[j] = true;
                        more = true;
                        for r in 0..6 {
                            js[(r, j)] = 0.0;
                            jac[(r, j)] = 0.0;
                        }
                    }
                }
                if !more {
                    break (step, pull);
                }
            };
            if close && pull.amax() < 1e-10 {
                reached = true;
                break 'damping;
            }
            let trial = bounds.project(&(q + step + pull), n);
            let mut k2 = ArmKinematics::default();
            forward_kinematics(model, &trial, &mut k2);
            let e2 = pose_error(&k2.tool, target);
            let c2 = weighted(&e2, l);
            if c2 < cost || close {
                q = trial;
                kin = k2;
                e = e2;
                cost = c2;
                lambda = (lambda / 3.0).max(1e-12);
                accepted = true;
                break;
            }
            lambda *= 4.0;
        }
        if reached || !accepted {
            break;
        }
    }
    if !reached {
        reached = lin(&e).norm() < IK_TOLERANCE * 1e3 && ang(&e).norm() < IK_TOLERANCE * 1e3;
    }
    Attempt { q, kin, e, reached }
}

/// Continuous joints (revolute without limits) turned by whole turns to within pi of the
/// seed (left as they are when already there, so that their bits do not change).
fn wrap_continuous(model: &ArmModel, q: &mut JVec, seed: &JVec) {
    use std::f64::consts::{PI, TAU};
    for j in 0..model.n {
        let joint = &model.joints[j];
        if joint.kind == crate::model::JointType::Revolute
            && joint.limits.is_none()
            && (q[j] - seed[j]).abs() > PI
        {
            q[j] = seed[j] + (q[j] - seed[j] - TAU * ((q[j] - seed[j]) / TAU).round());
        }
    }
}

/// Extra starts of the solver after the given ones, deterministic (a fixed generator):
/// first every combination of half turns of the first [`IK_FLIPPED_JOINTS`] continuous
/// joints (a wrist's roll, flex and roll reach the same frame with the flex negated and
/// both rolls turned by pi, which a solver cannot find by descending), then
/// [`IK_RANDOM_SEEDS`] drawn uniformly in the joint box (continuous joints within pi of
/// the first seed, unlimited prismatic joints at it).
fn perturbed_seeds(model: &ArmModel, base: &JVec, bounds: &JointBox) -> Vec<JVec> {
    let n = model.n;
    let continuous: Vec<usize> = (0..n)
        .filter(|&j| {
            model.joints[j].kind == crate::model::JointType::Revolute
                && model.joints[j].limits.is_none()
        })
        .take(IK_FLIPPED_JOINTS)
        .collect();
    let mut seeds = Vec::new();
    for pattern in 1..(1usize << continuous.len()) {
        let mut q = *base;
        for (bit, &j) in continuous.iter().enumerate() {
            if pattern & (1 << bit) != 0 {
                q[j] += std::f64::consts::PI;
            }
        }
        seeds.push(q);
    }
    // SplitMix64 (as in sim::rng, which model/ does not import).
    let mut state: u64 = 0x1C0F_FEE5_EED5_0001;
    let mut uniform = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..IK_RANDOM_SEEDS {
        let mut q = *base;
        for j in 0..n {
            let u = uniform();
            if bounds.lo[j].is_finite() && bounds.hi[j].is_finite() {
                q[j] = bounds.lo[j] + u * (bounds.hi[j] - bounds.lo[j]);
            } else if model.joints[j].kind == crate::model::JointType::Revolute {
                q[j] = base[j] + (2.0 * u - 1.0) * std::f64::consts::PI;
            }
        }
        seeds.push(q);
    }
    seeds
}

/// Half turns of up to this many continuous joints are tried as seeds (2^3 - 1 = 7 starts).
pub const IK_FLIPPED_JOINTS: usize = 3;
/// Starts drawn in the joint box after the given seeds and the half turns.
pub const IK_RANDOM_SEEDS: usize = 8;

/// One bounded attempt from `seed` (projected into the joint box), with the checks of a
/// solution: the pose reached, not near a singularity. It never returns
/// [`IkFailure::JointLimit`]: the box keeps every joint [`IK_LIMIT_MARGIN`] inside its
/// range.
pub fn solve_once(model: &ArmModel, target: &Frame, seed: &JVec) -> Result<JVec, IkFailure> {
    let a = descend(model, target, seed, &JointBox::of(model));
    check(model, seed, a)
}

fn check(model: &ArmModel, seed: &JVec, a: Attempt) -> Result<JVec, IkFailure> {
    if !a.reached {
        return Err(IkFailure::Unreachable {
            position: lin(&a.e).norm(),
            angle: ang(&a.e).norm(),
        });
    }
    let measure = singularity_measure(model, &a.kin);
    if measure < IK_SINGULARITY_TOLERANCE {
        return Err(IkFailure::Singular { measure });
    }
    let mut q = a.q;
    wrap_continuous(model, &mut q, seed);
    Ok(q)
}

/// Solves `FK(q) = target` for the tool frame inside the joint limits, starting at `seed`
/// (see [`solve_seeded`]).
pub fn solve(model: &ArmModel, target: &Frame, seed: &JVec) -> Result<JVec, IkFailure> {
    solve_seeded(model, target, &[*seed])
}

/// Solves `FK(q) = target` for the tool frame with every joint at least
/// [`IK_LIMIT_MARGIN`] inside its range, trying the starts in order and returning the
/// first solution: `seeds` (the given seed, then e.g. the robot's ready pose), then the
/// [`perturbed_seeds`] of the first. Each start is a bounded descent ([`descend`]); the
/// first one is usually the last (a solve that stays inside the box gives the bits of the
/// unbounded solver).
///
/// When no start gives a solution, the failure is the most useful of them: the pose
/// reached inside the box but only near a singularity ([`IkFailure::Singular`], the best
/// measure), else reached only outside the box ([`IkFailure::JointLimit`]: unbounded
/// descents from the same starts; of those that reach the pose at a regular
/// configuration, the one whose worst joint is least outside, and that joint), else the
/// closest pose found inside the box.
pub fn solve_seeded(model: &ArmModel, target: &Frame, seeds: &[JVec]) -> Result<JVec, IkFailure> {
    let Some(first) = seeds.first() else {
        return solve_seeded(model, target, &[mid_range(model)]);
    };
    let bounds = JointBox::of(model);
    let mut starts: Vec<JVec> = seeds.to_vec();
    starts.extend(perturbed_seeds(model, first, &bounds));
    let mut closest: Option<IkFailure> = None;
    let mut closest_cost = f64::INFINITY;
    let mut singular: Option<f64> = None;
    for s in &starts {
        let a = descend(model, target, s, &bounds);
        let cost = lin(&a.e).norm() + ang(&a.e).norm();
        match check(model, first, a) {
            Ok(q) => return Ok(q),
            Err(IkFailure::Singular { measure }) => {
                singular = Some(singular.map_or(measure, |m: f64| m.max(measure)));
            }
            Err(f) => {
                if cost < closest_cost {
                    closest_cost = cost;
                    closest = Some(f);
                }
            }
        }
    }
    // Reached inside the box, but only near a singularity.
    if let Some(measure) = singular {
        return Err(IkFailure::Singular { measure });
    }
    // Not reached inside the box: say which joint keeps the pose out of it.
    let free = JointBox::unbounded();
    let mut best: Option<(f64, IkFailure)> = None;
    for s in &starts {
        let a = descend(model, target, s, &free);
        if !a.reached || singularity_measure(model, &a.kin) < IK_SINGULARITY_TOLERANCE {
            continue;
        }
        let mut q = a.q;
        wrap_continuous(model, &mut q, first);
        let (v, j) = (0..model.n)
            .map(|j| (bounds.violation(q[j], j), j))
            .fold((0.0, 0), |m, v| if v.0 > m.0 { v } else { m });
        if v > 0.0
            && let Some(limits) = model.joints[j].limits
            && best.as_ref().is_none_or(|(b, _)| v < *b)
        {
            best = Some((
                v,
                IkFailure::JointLimit {
                    joint: j,
                    q: q[j],
                    limits,
                },
            ));
        }
    }
    if let Some((_, f)) = best {
        return Err(f);
    }
    Err(closest.unwrap_or(IkFailure::Unreachable {
        position: f64::INFINITY,
        angle: f64::INFINITY,
    }))
}

/// The default seed of an arm without one: the middle of each joint's range (0 for a joint
/// without limits).
pub fn mid_range(model: &ArmModel) -> JVec {
    let mut q = JVec::zeros();
    for j in 0..model.n {
        if let Some([lo, hi]) = model.joints[j].limits {
            q[j] = 0.5 * (lo + hi);
        }
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The IK preset's arms are solved from their ready poses without touching a limit, so
    /// the bounded descent gives the unbounded one's bits (the preset's q0 did not change
    /// when the limits became part of the solve), and the set-up returns them.
    #[test]
    fn a_descent_that_stays_inside_the_box_is_the_unbounded_one_bit_for_bit() {
        let s = crate::sim::presets::preset("panda_pair_ik")
            .expect("preset")
            .scenario;
        let sim = crate::Simulation::new(&s).expect("the IK preset compiles");
        let pose0 = frame_from_wire(s.object.pose0.as_ref().expect("pose0"));
        let ready = jvec(crate::model::builtin::PANDA.ready);
        for i in 0..2 {
            let arm = &sim.model.arms[i];
            let target = pose0.compose(&frame_from_wire(&s.object.grasps[i]));
            let bounded = descend(arm, &target, &ready, &JointBox::of(arm));
            let free = descend(arm, &target, &ready, &JointBox::unbounded());
            assert!(bounded.reached);
            assert_eq!(bounded.q, free.q, "arm {i}");
            assert_eq!(sim.model.part(&sim.x0.q, i), bounded.q, "arm {i}");
        }
    }
}
