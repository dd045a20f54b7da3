//! Running a compiled scenario: one closed-loop evaluation and the integrators
//! ([`closed_loop`]), the run with its recording ([`simulation`]), runs that share a
//! model in SIMD batches ([`batch`]), presets ([`presets`]), job requests and sweeps
//! ([`sweep`]), and the deterministic noise source ([`rng`]).

pub mod batch;
pub mod clock;
pub mod closed_loop;
pub mod presets;
pub mod rng;
pub mod simulation;
pub mod sweep;
