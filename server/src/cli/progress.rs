//! A progress bar on stderr, shown only when stderr is a terminal and the run has lasted
//! longer than a second (short runs and pipes stay quiet).

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

pub struct Progress {
    enabled: bool,
    start: Instant,
    last_draw: Option<Instant>,
}

/// Delay before the bar appears.
const SHOW_AFTER: Duration = Duration::from_secs(1);
/// Redraw at most this often.
const REDRAW: Duration = Duration::from_millis(100);
const WIDTH: usize = 40;

impl Progress {
    pub fn stderr() -> Self {
        Self {
            enabled: std::io::stderr().is_terminal(),
            start: Instant::now(),
            last_draw: None,
        }
    }

    pub fn update(&mut self, t: f64, duration: f64) {
        if !self.enabled || self.start.elapsed() < SHOW_AFTER {
            return;
        }
        if self.last_draw.is_some_and(|d| d.elapsed() < REDRAW) {
            return;
        }
        self.last_draw = Some(Instant::now());
        let frac = if duration > 0.0 {
            (t / duration).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let filled = (frac * WIDTH as f64).round() as usize;
        let elapsed = self.start.elapsed().as_secs_f64();
        let eta = if frac > 0.0 {
            elapsed * (1.0 - frac) / frac
        } else {
            0.0
        };
        eprint!(
            "\r[{}{}] {:5.1}%  t = {t:.3}/{duration:.3} s  eta {eta:.0} s ",
            "#".repeat(filled),
            "-".repeat(WIDTH - filled),
            frac * 100.0
        );
        let _ = std::io::stderr().flush();
    }

    pub fn finish(&mut self) {
        if self.last_draw.is_some() {
            eprintln!();
        }
    }
}
