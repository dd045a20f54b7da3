//! coopsim simulation core.
pub mod robot;
pub mod spatial;
