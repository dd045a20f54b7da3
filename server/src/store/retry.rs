//! Retries of store calls that failed for a passing reason ([`StoreError::is_transient`]):
//! capped exponential backoff with jitter. A worker retries until the store answers (a
//! run's result or row waits in memory meanwhile; it is never dropped nor turned into a
//! failure), a request handler for at most [`HANDLER_BUDGET`] before it answers 503 with
//! `Retry-After: `[`RETRY_AFTER_S`]. [`Health`] keeps what the calls said for `/healthz`.

use super::{Fault, StoreError};
use std::sync::Mutex;
use std::time::Duration;

/// The first wait after a transient failure: a lost connection is usually replaced by
/// the pool at once, a busy SQLite file free within milliseconds.
pub const FIRST: Duration = Duration::from_millis(50);

/// The longest wait between two tries (the wait doubles up to it): once the database is
/// back, the work resumes within this (plus the call itself).
pub const CAP: Duration = Duration::from_secs(2);

/// How long a request handler retries before it answers 503: long enough to ride over a
/// database restart's second, short enough for a client's patience.
pub const HANDLER_BUDGET: Duration = Duration::from_secs(2);

/// The `Retry-After` [s] of a 503 for a store that does not answer: about when the
/// backoff of the workers tries again at its longest.
pub const RETRY_AFTER_S: u64 = 2;

/// The waits between tries: [`FIRST`] doubling up to [`CAP`], each drawn uniformly in
/// its upper half (so that instances that lost the database together do not come back
/// in lockstep, and no wait is shorter than half its step).
#[derive(Debug)]
pub struct Backoff {
    step: Duration,
    seed: u64,
    /// Tries that failed so far.
    pub failures: u32,
}

impl Default for Backoff {
    fn default() -> Self {
        Backoff::new()
    }
}

impl Backoff {
    pub fn new() -> Backoff {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Backoff {
            step: FIRST,
            seed: nanos ^ u64::from(std::process::id()).rotate_left(32),
            failures: 0,
        }
    }

    /// The wait before the next try (and the step after it doubled).
    pub fn next_wait(&mut self) -> Duration {
        self.failures += 1;
        // SplitMix64: a uniform draw, no dependency needed for jitter.
        self.seed = self.seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        let unit = (z >> 11) as f64 / (1u64 << 53) as f64;
        let wait = self.step.mul_f64(0.5 + 0.5 * unit);
        self.step = (self.step * 2).min(CAP);
        wait
    }
}

/// What the store's last calls said, for `/healthz`: `ok`, `unavailable` (the last call
/// failed for a passing reason, none succeeded since) or `full` (a write failed on a
/// full disk within [`FULL_SHOWN`]: reads go on meanwhile, so only time clears it; a
/// worker whose write waits tries again at least every [`CAP`]).
#[derive(Debug, Default)]
pub struct Health {
    state: Mutex<HealthState>,
}

#[derive(Debug, Default)]
struct HealthState {
    /// The last transient failure: its fault, message and time [ms].
    failure: Option<(Fault, String, i64)>,
    /// The last success's time [ms].
    ok_ms: i64,
}

/// How long a full disk shows on `/healthz` after its last failed write.
pub const FULL_SHOWN: Duration = Duration::from_secs(5);

impl Health {
    /// Records a call's outcome.
    pub fn record<T>(&self, out: &Result<T, StoreError>) {
        let now = crate::time::now_ms();
        let mut g = self.state.lock().unwrap_or_else(|p| p.into_inner());
        match out {
            Ok(_) => g.ok_ms = now,
            Err(e) if e.is_transient() => g.failure = Some((e.fault, e.message.clone(), now)),
            Err(_) => {}
        }
    }

    /// The store's state now: None when healthy, else its fault and last message.
    pub fn fault(&self) -> Option<(Fault, String)> {
        let now = crate::time::now_ms();
        let g = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let (fault, message, at) = g.failure.as_ref()?;
        let shown = match fault {
            Fault::Full => now - at <= i64::try_from(FULL_SHOWN.as_millis()).unwrap_or(i64::MAX),
            _ => *at >= g.ok_ms,
        };
        shown.then(|| (*fault, message.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_waits_double_to_the_cap_within_their_upper_half() {
        let mut b = Backoff::new();
        let mut step = FIRST;
        for _ in 0..12 {
            let w = b.next_wait();
            assert!(
                w >= step / 2 && w <= step,
                "{w:?} outside [{:?}, {step:?}]",
                step / 2
            );
            step = (step * 2).min(CAP);
        }
        assert_eq!(b.failures, 12);
        assert!(b.next_wait() >= CAP / 2);
    }
}
