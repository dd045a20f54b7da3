//! Energy and the Lyapunov function: the kinetic energy of the closed chain, the total
//! mechanical energy for the energy balance, and V of (44)-(46) (V_g of (63) under
//! imperfect gravity compensation).

use crate::control::laws::{ControlAction, TaskSpaceLaw, gravitational_potential};
use crate::dynamics::chain::{ChainData, ChainModel};
use crate::dynamics::spatial::*;

/// Kinetic energy of arms and object [J]: `1/2 qd^T M qd + 1/2 v_o^T M_o v_o`, which is
/// `1/2 v^T M_e v` of (44) under the constraint (no J inverse needed). The dynamics stage
/// of `data` must be at `qd`.
pub fn kinetic_energy(model: &ChainModel, qd: &ChainVec, data: &ChainData) -> f64 {
    let [n1, n2] = model.n();
    let (a, b) = (model.part(qd, 0), model.part(qd, 1));
    let arms = 0.5
        * (dot_n(&a, &jmat_mul(&data.mass[0], &a, n1), n1)
            + dot_n(&b, &jmat_mul(&data.mass[1], &b, n2), n2));
    let obj = &model.object;
    let r = data.object.rot;
    let w = ang(&data.v_o);
    let obj_ke = 0.5 * obj.mass * lin(&data.v_o).norm_squared()
        + 0.5 * w.dot(&(r * obj.inertia * r.transpose() * w));
    arms + obj_ke
}

/// Kinetic plus gravitational potential energy (relative to z = 0) [J].
pub fn total_energy(model: &ChainModel, qd: &ChainVec, data: &ChainData) -> f64 {
    let ones = [JVec::repeat(1.0); 2];
    kinetic_energy(model, qd, data) + gravitational_potential(model, data, &ones, model.object.mass)
}

/// Lyapunov function V (44), plus U_g - U_g-hat (63) under imperfect compensation [J].
pub fn lyapunov(
    model: &ChainModel,
    ctrl: &TaskSpaceLaw,
    qd: &ChainVec,
    action: &ControlAction,
    data: &ChainData,
) -> f64 {
    kinetic_energy(model, qd, data)
        + ctrl.potential(&action.e, &action.q_err)
        + ctrl.gravity_potential_mismatch(model, data)
}
