//! Inverse kinematics for setting up a closed chain: given where the object starts and
//! where each tool grasps it, find each arm's configuration so that the chain closes at
//! t = 0.
//!
//! Damped least squares (Levenberg-Marquardt) on the SE(3) error of the tool frame,
//! `e = [p* - p; rotation vector of R* R^T]` in world axes, from a seed configuration. For
//! a redundant arm the self-motion is then resolved toward the seed by gradient
//! projection, `dq = J^+ e + (I - J^+ J) (q_seed - q) / 2`, so the solution is the one
//! nearest the seed on its self-motion manifold (locally).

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
/// A solution closer than this to a joint limit is refused [rad, m].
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
    /// The target pose is out of reach from the seed: the closest pose found.
    Unreachable { position: f64, angle: f64 },
    /// The solution is at (near) a singularity.
    Singular { measure: f64 },
    /// The solution is within [`IK_LIMIT_MARGIN`] of (or beyond) joint `joint`'s limits.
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

/// Solves `FK(q) = target` for the tool frame, starting at `seed`.
pub fn solve(model: &ArmModel, target: &Frame, seed: &JVec) -> Result<JVec, IkFailure> {
    let n = model.n;
    let mut kin = ArmKinematics::default();
    let mut q = *seed;
    forward_kinematics(model, &q, &mut kin);
    let l = reach(model, &kin).max(1e-3);
    let mut e = pose_error(&kin.tool, target);
    let mut cost = weighted(&e, l);
    let mut lambda = 1e-2;
    let redundant = n > 6;
    let mut reached = false;
    for _ in 0..IK_MAX_ITERATIONS {
        let close = lin(&e).norm() < IK_TOLERANCE && ang(&e).norm() < IK_TOLERANCE;
        let pull = if redundant && close {
            null_space(&kin.jacobian, &((seed - q) * 0.5), n).unwrap_or_else(JVec::zeros)
        } else {
            JVec::zeros()
        };
        if close && pull.amax() < 1e-10 {
            reached = true;
            break;
        }
        // Scale the linear rows so that the damping weighs metres and radians alike.
        let mut js = kin.jacobian;
        let mut es = e;
        for r in 0..3 {
            for c in 0..n {
                js[(r, c)] /= l;
            }
            es[r] /= l;
        }
        let mut accepted = false;
        for _ in 0..20 {
            let damping = if close { 0.0 } else { lambda };
            let Some(step) = damped_step(&js, &es, n, damping) else {
                lambda *= 10.0;
                continue;
            };
            let trial = q + step + pull;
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
        if !accepted {
            break;
        }
    }
    if !reached {
        let close = lin(&e).norm() < IK_TOLERANCE * 1e3 && ang(&e).norm() < IK_TOLERANCE * 1e3;
        if !close {
            return Err(IkFailure::Unreachable {
                position: lin(&e).norm(),
                angle: ang(&e).norm(),
            });
        }
    }
    for j in 0..n {
        if let Some([lo, hi]) = model.joints[j].limits
            && (q[j] < lo + IK_LIMIT_MARGIN || q[j] > hi - IK_LIMIT_MARGIN)
        {
            return Err(IkFailure::JointLimit {
                joint: j,
                q: q[j],
                limits: [lo, hi],
            });
        }
    }
    let measure = singularity_measure(model, &kin);
    if measure < IK_SINGULARITY_TOLERANCE {
        return Err(IkFailure::Singular { measure });
    }
    Ok(q)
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
