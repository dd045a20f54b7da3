//! # coopsim simulation core
//!
//! Two robot arms rigidly holding one object, regulated by the task-space scheme of
//! Caccavale, Chiacchio & Chiaverini, "Task-space regulation of cooperative manipulators",
//! Automatica 36 (2000) 879-887, with the conventions and corrections of the project's
//! SPEC. Equation numbers in doc comments are the paper's.
//!
//! Architecture (after Pinocchio/MuJoCo): immutable models ([`robot::ArmModel`],
//! [`chain::ChainModel`], [`control::Controller`]) apart from per-state data
//! ([`robot::ArmKinematics`], [`chain::ChainData`], [`control::ControllerState`]);
//! algorithms are free functions over them; [`simulation::Simulation`] compiles a
//! scenario once and runs it. Pure Rust: no wasm, HTTP or async types here.
//!
//! ```
//! let scenario = coopsim_sim::presets::preset("consistent").unwrap().scenario;
//! let mut short = scenario.clone();
//! short.sim.duration = 0.05;
//! short.sim.record_dt = 0.01;
//! let sim = coopsim_sim::Simulation::new(&short).unwrap();
//! let result = sim.run(&mut coopsim_sim::NoObserver).unwrap();
//! assert_eq!(result.series.len(), 6);
//! ```

pub mod chain;
pub mod cholesky;
mod clock;
pub mod closed_loop;
pub mod control;
pub mod equilibrium;
pub mod grasp;
#[cfg(any(feature = "plot", target_arch = "wasm32"))]
pub mod plot;
pub mod presets;
pub mod rng;
pub mod robot;
pub mod simulation;
pub mod spatial;
pub mod sweep;
pub mod taskspace;
#[cfg(target_arch = "wasm32")]
pub mod wasm;

pub use simulation::{NoObserver, Observer, RunError, Simulation, run_json};
