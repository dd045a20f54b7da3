//! The paper's analysis next to the simulation: equilibria ([`equilibrium`]: closed forms
//! and Newton predictions) and the energy and Lyapunov functions ([`energy`], (44)-(46),
//! (63)).

pub mod energy;
pub mod equilibrium;
