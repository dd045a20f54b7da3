//! `/metrics`: the service's counters in the Prometheus text format 0.0.4, written by
//! `prometheus-client` (the Prometheus project's Rust client) from a registry of its own
//! per manager (no global state: several servers in one process keep their counts apart).

use coopsim_api::JobStatus;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;

/// The `Content-Type` of `/metrics`.
pub const CONTENT_TYPE: &str = prometheus_client::encoding::prometheus_text::CONTENT_TYPE;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StatusLabel {
    status: &'static str,
}

/// Counters of the job service (all since the process started, except the gauges).
pub struct Metrics {
    registry: Registry,
    pub steps: Counter,
    /// Simulated time of completed runs [s].
    pub simulated_seconds: Counter<f64, AtomicU64>,
    /// Worker wall time spent simulating [s].
    pub busy_seconds: Counter<f64, AtomicU64>,
    pub runs: Counter,
    pub jobs_finished: Counter,
    /// Scenario compilations (`Simulation::new`): one at each submission, one before
    /// each run.
    pub compiles: Counter,
    jobs: Family<StatusLabel, Gauge>,
    queue_length: Gauge,
    workers: Gauge,
    steps_per_second: Gauge<f64, AtomicU64>,
}

impl Metrics {
    pub fn new(workers: usize) -> Metrics {
        let mut registry = Registry::with_prefix("coopsim");
        let m = Metrics {
            steps: Counter::default(),
            simulated_seconds: Counter::default(),
            busy_seconds: Counter::default(),
            runs: Counter::default(),
            jobs_finished: Counter::default(),
            compiles: Counter::default(),
            jobs: Family::default(),
            queue_length: Gauge::default(),
            workers: Gauge::default(),
            steps_per_second: Gauge::default(),
            registry: Registry::default(),
        };
        registry.register("jobs", "Stored jobs by status", m.jobs.clone());
        registry.register(
            "queue_length",
            "Jobs waiting for a worker",
            m.queue_length.clone(),
        );
        registry.register(
            "workers",
            "Simulations that can run at once",
            m.workers.clone(),
        );
        registry.register(
            "runs",
            "Simulation runs completed since start",
            m.runs.clone(),
        );
        registry.register(
            "simulated_seconds",
            "Simulated time of completed runs since start",
            m.simulated_seconds.clone(),
        );
        registry.register(
            "steps",
            "Integration steps of completed runs since start",
            m.steps.clone(),
        );
        registry.register(
            "busy_seconds",
            "Worker wall time spent simulating since start",
            m.busy_seconds.clone(),
        );
        registry.register(
            "steps_per_second",
            "Integration steps per second of worker time (one worker's throughput)",
            m.steps_per_second.clone(),
        );
        registry.register(
            "scenario_compiles",
            "Scenario compilations: one per submission, one before each run",
            m.compiles.clone(),
        );
        registry.register(
            "jobs_finished",
            "Jobs ended since start",
            m.jobs_finished.clone(),
        );
        m.workers.set(i64::try_from(workers).unwrap_or(i64::MAX));
        Metrics { registry, ..m }
    }

    /// The exposition, with the gauges set from the store's counts and the queue.
    pub fn render(&self, counts: &[(JobStatus, u64)], queue_length: usize) -> String {
        for (status, n) in counts {
            self.jobs
                .get_or_create(&StatusLabel {
                    status: status.as_str(),
                })
                .set(i64::try_from(*n).unwrap_or(i64::MAX));
        }
        self.queue_length
            .set(i64::try_from(queue_length).unwrap_or(i64::MAX));
        let busy = self.busy_seconds.get();
        self.steps_per_second.set(if busy > 0.0 {
            self.steps.get() as f64 / busy
        } else {
            0.0
        });
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::prometheus_text::encode(&mut out, &self.registry);
        out
    }
}
