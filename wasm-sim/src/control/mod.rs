//! The controller side of the scheme: cooperative task-space variables and set-points
//! ([`taskspace`], (1)-(7), (14)-(19), (21)), the grasp algebra ([`grasp`], (10)-(11)) and
//! the regulators ([`laws`], (20), (24), (55)-(56), (60)), and the one interface every
//! law goes through ([`controller`]).

pub mod controller;
pub mod grasp;
pub mod laws;
pub mod taskspace;
