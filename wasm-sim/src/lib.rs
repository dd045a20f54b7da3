//! # coopsim simulation core
//!
//! Two robot arms rigidly holding one object, regulated by the task-space scheme of
//! Caccavale, Chiacchio & Chiaverini, "Task-space regulation of cooperative manipulators",
//! Automatica 36 (2000) 879-887, with the conventions and corrections of the project's
//! SPEC. Equation numbers in doc comments are the paper's.
//!
//! Layout, by stage (after Pinocchio and MuJoCo):
//! * [`model`]: arm models (DH, URDF, built-in robots) and the compile step that turns a
//!   scenario into a [`Simulation`] (with the inverse-kinematics set-up);
//! * [`dynamics`]: one arm's algorithms and the closed chain's KKT solve;
//! * [`control`]: task-space variables, grasp algebra, the regulators;
//! * [`analysis`]: the paper's equilibria, energy and the Lyapunov function;
//! * [`sim`]: integration, recording, batches of runs in SIMD lanes, presets, sweeps;
//! * [`labs`]: teaching labs, student variants and their computed answers.
//!
//! Immutable models ([`model::ArmModel`], [`dynamics::chain::ChainModel`],
//! [`control::laws::TaskSpaceLaw`]) stay apart from per-state data
//! ([`dynamics::arm::ArmKinematics`], [`dynamics::chain::ChainData`],
//! [`control::laws::ControllerState`]); algorithms are free functions over them. An arm
//! has any number n of joints from 6 to [`dynamics::spatial::MAX_JOINTS`]; joint-space
//! buffers have that fixed capacity, so a step never allocates. The per-state data and
//! the algorithms are generic over their scalar ([`dynamics::real::Real`]): `f64` for one
//! run, `Lanes<L>` for L runs in SIMD lanes, each lane bit-identical to its own run. Pure
//! Rust: no wasm, HTTP or async types here.
//!
//! ```
//! let scenario = coopsim_sim::sim::presets::preset("consistent").unwrap().scenario;
//! let mut short = scenario.clone();
//! short.sim.duration = 0.05;
//! short.sim.record_dt = 0.01;
//! let sim = coopsim_sim::Simulation::new(&short).unwrap();
//! let result = sim.run(&mut coopsim_sim::NoObserver).unwrap();
//! assert_eq!(result.series.len(), 6);
//! ```

pub mod analysis;
pub mod control;
pub mod dynamics;
pub mod labs;
pub mod model;
#[cfg(any(feature = "plot", target_arch = "wasm32"))]
pub mod plot;
pub mod sim;
#[cfg(all(target_arch = "wasm32", not(feature = "sweep-module")))]
pub mod wasm;
#[cfg(all(target_arch = "wasm32", feature = "sweep-module"))]
pub mod wasm_sweep;

pub use sim::presets;
pub use sim::simulation::{NoObserver, Observer, RunError, Simulation, run_json};
pub use sim::sweep;
