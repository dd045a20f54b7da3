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
    /// Runs of sweeps that ran in a batch of SIMD lanes with other runs.
    pub batched_runs: Counter,
    pub jobs_finished: Counter,
    /// Scenario compilations (`Simulation::new`): one at each submission, one before
    /// each run.
    pub compiles: Counter,
    /// Work items this instance took over from an instance whose lease had expired.
    pub takeovers: Counter,
    jobs: Family<StatusLabel, Gauge>,
    leases_held: Gauge,
    cluster_leases: Gauge,
    cluster_items_queued: Gauge,
    cluster_leases_expired: Gauge,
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
            batched_runs: Counter::default(),
            jobs_finished: Counter::default(),
            compiles: Counter::default(),
            takeovers: Counter::default(),
            jobs: Family::default(),
            leases_held: Gauge::default(),
            cluster_leases: Gauge::default(),
            cluster_items_queued: Gauge::default(),
            cluster_leases_expired: Gauge::default(),
            queue_length: Gauge::default(),
            workers: Gauge::default(),
            steps_per_second: Gauge::default(),
            registry: Registry::default(),
        };
        registry.register("jobs", "Stored jobs by status", m.jobs.clone());
        registry.register(
            "queue_length",
            "Jobs waiting for a worker (the shared queue)",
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
            "batched_runs",
            "Runs of sweeps completed in a batch of SIMD lanes with other runs",
            m.batched_runs.clone(),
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
        registry.register(
            "lease_takeovers",
            "Work items this instance took over from an instance whose lease had expired",
            m.takeovers.clone(),
        );
        registry.register(
            "leases_held",
            "Work items this instance holds a lease on",
            m.leases_held.clone(),
        );
        registry.register(
            "cluster_leases",
            "Work items leased with a live lease, over all instances",
            m.cluster_leases.clone(),
        );
        registry.register(
            "cluster_items_queued",
            "Work items (single runs, runs of sweeps) waiting for an instance",
            m.cluster_items_queued.clone(),
        );
        registry.register(
            "cluster_leases_expired",
            "Work items whose lease expired and that no instance has taken over yet",
            m.cluster_leases_expired.clone(),
        );
        m.workers.set(i64::try_from(workers).unwrap_or(i64::MAX));
        Metrics { registry, ..m }
    }

    /// The exposition, with the gauges set from the store's counts, the shared queue
    /// and the leases (this instance's and the cluster's).
    pub fn render(
        &self,
        counts: &[(JobStatus, u64)],
        cluster: &crate::store::ClusterCounts,
        leases_held: usize,
    ) -> String {
        let gauge = |n: u64| i64::try_from(n).unwrap_or(i64::MAX);
        let queue_length = crate::store::queued(counts);
        self.leases_held.set(gauge(leases_held as u64));
        self.cluster_leases.set(gauge(cluster.leases));
        self.cluster_items_queued.set(gauge(cluster.items_queued));
        self.cluster_leases_expired.set(gauge(cluster.expired));
        for (status, n) in counts {
            self.jobs
                .get_or_create(&StatusLabel {
                    status: status.as_str(),
                })
                .set(i64::try_from(*n).unwrap_or(i64::MAX));
        }
        self.queue_length.set(gauge(queue_length));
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
