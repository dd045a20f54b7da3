//! `coopsim`: the command line of the cooperative-manipulator simulator.
//!
//! * `coopsim run SCENARIO.json [--out RESULT.json]`: run a v1 scenario (or a reference
//!   fixture `{"scenario": ..., "expected": ...}`) and write the result JSON.
//! * `coopsim run --preset NAME`: run a built-in preset.
//! * `coopsim sweep SWEEP.json [--lanes L] [--threads N]`: run a grid or Monte Carlo
//!   sweep on this machine (runs that share their model in SIMD batches of L) and write
//!   its table, the job service's sweep result JSON.
//! * `coopsim presets [NAME]`: list the presets, or print one preset's scenario JSON.
//! * `coopsim urdf ROBOT.urdf [--base LINK] [--tip LINK]`: the link tree of a URDF, and the
//!   arm a chain of it makes (joints, limits, bodies) — to choose `base_link`/`tip_link`.
//! * `coopsim serve [--addr A] [--db PATH] [--workers N] ...`: the REST job service with
//!   the browser page (see the README and `/docs`).
//! * `coopsim lab list | show | variant | answers | sheet | grade`: the teaching labs;
//!   `coopsim lab grade LAB SHEET.csv PROGRESS.json...` prints a grade table.
//!
//! Exit codes: 0 success, 1 simulation failure, 2 invalid input or usage.

mod progress;

use clap::{Parser, Subcommand};
use coopsim_sim::{Simulation, presets};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "coopsim",
    version,
    about = "Two robot arms holding one object under task-space regulation (Caccavale, Chiacchio & Chiaverini 2000)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario file or a preset and write the result JSON (stdout by default).
    Run {
        /// Scenario file (format v1, or a reference fixture with a "scenario" key).
        #[arg(required_unless_present = "preset", conflicts_with = "preset")]
        scenario: Option<PathBuf>,
        /// Run a built-in preset instead of a file (see `coopsim presets`).
        #[arg(long)]
        preset: Option<String>,
        /// Write the result here instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Indent the JSON.
        #[arg(long)]
        pretty: bool,
        /// Leave out the time series (summary and warnings only).
        #[arg(long)]
        summary_only: bool,
    },
    /// Run a parameter sweep (grid or Monte Carlo) on this machine and write its table
    /// (the sweep result JSON of the job service; stdout by default).
    Sweep {
        /// The sweep: `{"sweep": {...}}` as submitted to POST /v1/jobs, or the sweep
        /// object itself.
        file: PathBuf,
        /// Write the result here instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Indent the JSON.
        #[arg(long)]
        pretty: bool,
        /// Runs per SIMD batch (1: each run alone; 2, 4 or 8). Runs that share their
        /// model share a batch; each run's row is the same either way.
        #[arg(long, default_value_t = coopsim_sim::sim::batch::BATCH_LANES)]
        lanes: usize,
        /// Threads [default: the machine's cores].
        #[arg(long)]
        threads: Option<usize>,
        /// Most runs accepted.
        #[arg(long, default_value_t = 4096)]
        max_runs: usize,
    },
    /// List the presets, or print the scenario JSON of one.
    Presets {
        /// Preset to print.
        name: Option<String>,
    },
    /// Show a URDF's link tree, and the arm that the chain from --base to --tip makes.
    Urdf {
        /// The URDF file.
        file: PathBuf,
        /// First link of the chain (default: the root link).
        #[arg(long)]
        base: Option<String>,
        /// Last link of the chain.
        #[arg(long)]
        tip: Option<String>,
        /// A joint held fixed, as NAME=VALUE (repeat for several).
        #[arg(long = "lock", value_name = "NAME=VALUE")]
        locked: Vec<String>,
    },
    /// Serve the REST job API (/v1, docs at /docs) and the browser page (/).
    Serve(ServeArgs),
    /// Teaching labs: the labs, a student's variant and answers, a class sheet, grading.
    Lab {
        #[command(subcommand)]
        command: LabCommand,
    },
}

#[derive(Subcommand)]
enum LabCommand {
    /// List the shipped labs.
    List,
    /// Print a lab (format coopsim-lab-v1) as JSON.
    Show {
        /// A shipped lab's id (see `coopsim lab list`) or a lab file.
        lab: String,
    },
    /// Print a student's variant (the varied parameters and every step's scenario) as JSON.
    Variant {
        /// A shipped lab's id or a lab file.
        lab: String,
        #[command(flatten)]
        who: Who,
    },
    /// Compute a variant's answers (runs the steps the questions need) and print them as JSON.
    Answers {
        /// A shipped lab's id or a lab file.
        lab: String,
        #[command(flatten)]
        who: Who,
    },
    /// Compute a class's instructor sheet here (the CSV of the server's class job).
    Sheet {
        /// A shipped lab's id or a lab file.
        lab: String,
        /// A text file of student ids, one per line (blank lines and `#` comments skipped).
        students: PathBuf,
        /// Write the CSV here instead of stdout.
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Grade students' progress files against an instructor sheet: a verdict per
    /// question and a score per student.
    Grade {
        /// A shipped lab's id or a lab file.
        lab: String,
        /// The instructor sheet (CSV, from the server's class job or `coopsim lab sheet`).
        sheet: PathBuf,
        /// The students' exported progress files (coopsim-lab-progress-v1).
        #[arg(required = true)]
        progress: Vec<PathBuf>,
        /// Print the grades as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// Whose variant: a student id or a seed.
#[derive(clap::Args)]
#[group(required = true, multiple = false)]
struct Who {
    /// The student id (its seed is the FNV-1a hash of the trimmed id, as in the page).
    #[arg(long)]
    student: Option<String>,
    /// The seed (0: the reference variant).
    #[arg(long)]
    seed: Option<u64>,
}

#[derive(clap::Args)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "COOPSIM_ADDR", default_value = "127.0.0.1:8080")]
    addr: std::net::SocketAddr,
    /// SQLite database file (created if missing); not used with --database-url.
    #[arg(long, env = "COOPSIM_DB", default_value = "coopsim.db")]
    db: PathBuf,
    /// PostgreSQL database (postgres://user[:password]@host:port/dbname, or
    /// postgres://user@/dbname?host=/socket/dir): several instances on one database
    /// share the queue, the sweeps, progress and cancel.
    #[arg(long, env = "COOPSIM_DATABASE_URL")]
    database_url: Option<String>,
    /// Lease of a work item in milliseconds: an instance that dies loses its work to
    /// the others after at most this long (renewed every quarter lease, at most every
    /// 250 ms).
    #[arg(long, env = "COOPSIM_LEASE_MS", default_value_t = 10_000)]
    lease_ms: u64,
    /// Simulations running at once (default: the number of cores).
    #[arg(long, env = "COOPSIM_WORKERS")]
    workers: Option<usize>,
    /// Runs of a sweep one worker runs together in SIMD lanes: 1 (every run alone), 2,
    /// 4 or 8 (default: one SIMD register, 2 in a default x86-64 build, 4 with AVX).
    #[arg(long, env = "COOPSIM_LANES")]
    lanes: Option<usize>,
    /// Queued jobs before submissions are refused with 429.
    #[arg(long, env = "COOPSIM_QUEUE_LIMIT", default_value_t = 1000)]
    queue_limit: usize,
    /// Largest request body in bytes.
    #[arg(long, env = "COOPSIM_MAX_BODY_BYTES", default_value_t = 4 << 20)]
    max_body_bytes: usize,
    /// Integration steps allowed per job (all runs of a sweep together).
    #[arg(long, env = "COOPSIM_MAX_JOB_STEPS", default_value_t = 1_000_000_000)]
    max_job_steps: u64,
    /// Runs allowed per sweep.
    #[arg(long, env = "COOPSIM_MAX_SWEEP_RUNS", default_value_t = 4096)]
    max_sweep_runs: usize,
    /// Jobs kept in the database; beyond it the oldest finished ones are deleted.
    #[arg(long, env = "COOPSIM_MAX_STORED_JOBS", default_value_t = 10_000)]
    max_stored_jobs: u64,
    /// Recorded samples allowed per run (its whole result is stored): checked at
    /// submission (422) and again before the run.
    #[arg(long, env = "COOPSIM_MAX_RUN_SAMPLES", default_value_t = 100_000)]
    max_run_samples: u64,
    /// Starts allowed per job: a job whose every attempt was cut short (a crash or a
    /// lost lease during the run; a graceful stop is not counted) ends failed ("gave
    /// up after N attempts").
    #[arg(long, env = "COOPSIM_MAX_ATTEMPTS", default_value_t = 3)]
    max_attempts: u32,
    /// An origin (scheme://host[:port]) whose pages may call the API, besides this
    /// server's own page; repeat, or separate with commas. Default: none.
    #[arg(
        long = "cors-origin",
        env = "COOPSIM_CORS_ORIGIN",
        value_delimiter = ',',
        value_name = "ORIGIN"
    )]
    cors_origins: Vec<String>,
    /// Directory of the browser page (default: web/ of the source tree when built).
    #[arg(long, env = "COOPSIM_WEB_DIR")]
    web_dir: Option<PathBuf>,
    /// The instructor token (16 to 512 visible ASCII characters) that unlocks the labs'
    /// answers and class sheets (clients send `Authorization: Bearer TOKEN`). Prefer the
    /// environment variable: a command line is visible to other users. Default: none,
    /// and the server gives no answers.
    #[arg(
        long,
        env = "COOPSIM_INSTRUCTOR_TOKEN",
        hide_env_values = true,
        value_name = "TOKEN"
    )]
    instructor_token: Option<String>,
}

fn serve(args: ServeArgs) -> Result<(), Failure> {
    use tracing_subscriber::EnvFilter;
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_env("COOPSIM_LOG")
                .unwrap_or_else(|_| EnvFilter::new("info,tower_http=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let bad = |field: &str, why: &str| invalid(format!("--{field}: {why}"));
    if args.workers == Some(0) {
        return Err(bad("workers", "must be at least 1"));
    }
    if let Some(l) = args.lanes
        && ![1, 2, 4, 8].contains(&l)
    {
        return Err(bad("lanes", &format!("must be 1, 2, 4 or 8, got {l}")));
    }
    if args.queue_limit == 0 {
        return Err(bad("queue-limit", "must be at least 1"));
    }
    if args.max_sweep_runs == 0 {
        return Err(bad("max-sweep-runs", "must be at least 1"));
    }
    if args.lease_ms < 100 {
        return Err(bad("lease-ms", "must be at least 100"));
    }
    if let Some(url) = &args.database_url
        && !(url.starts_with("postgres://") || url.starts_with("postgresql://"))
    {
        return Err(bad(
            "database-url",
            "must start with postgres:// or postgresql://",
        ));
    }
    if args.max_attempts == 0 {
        return Err(bad("max-attempts", "must be at least 1"));
    }
    let cors_origins = args
        .cors_origins
        .iter()
        .map(|o| coopsim_server::parse_origin(o.trim()).map_err(|e| bad("cors-origin", &e)))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(dir) = &args.web_dir
        && !dir.join("index.html").exists()
    {
        return Err(bad(
            "web-dir",
            &format!("{} has no index.html", dir.display()),
        ));
    }
    let instructor_token = args
        .instructor_token
        .as_deref()
        .map(coopsim_server::labs::InstructorToken::new)
        .transpose()
        .map_err(|e| bad("instructor-token", &e))?;
    let defaults = coopsim_server::ServeConfig::default();
    let config = coopsim_server::ServeConfig {
        addr: args.addr,
        db: args.db,
        database_url: args.database_url,
        limits: coopsim_server::jobs::Limits {
            workers: args.workers.unwrap_or(defaults.limits.workers),
            queue_limit: args.queue_limit,
            max_job_steps: args.max_job_steps,
            max_sweep_runs: args.max_sweep_runs,
            max_stored_jobs: args.max_stored_jobs,
            max_run_samples: args.max_run_samples,
            max_attempts: args.max_attempts,
            lease_ms: args.lease_ms,
            lanes: args.lanes.unwrap_or(defaults.limits.lanes),
        },
        max_body_bytes: args.max_body_bytes,
        web_dir: args.web_dir.or(defaults.web_dir),
        shutdown_grace: defaults.shutdown_grace,
        cors_origins,
        instructor_token,
    };
    match &config.web_dir {
        None => {
            tracing::warn!("no web page directory (web/index.html not found): serving the API only")
        }
        Some(dir) if !dir.join("pkg/coopsim_sim.js").exists() => tracing::warn!(
            "{} has no pkg/ (the page's wasm build): run `bash scripts/build-web.sh` first, or start with `bash scripts/serve.sh`",
            dir.display()
        ),
        Some(_) => {}
    }
    let rt = tokio::runtime::Runtime::new().map_err(|e| Failure {
        message: format!("cannot start the runtime: {e}"),
        code: 1,
    })?;
    rt.block_on(async move {
        let server = coopsim_server::Server::start(config)
            .await
            .map_err(|e| Failure {
                message: e,
                code: 1,
            })?;
        eprintln!(
            "coopsim serving on http://{} (API docs at http://{}/docs)",
            server.addr, server.addr
        );
        shutdown_signal().await;
        tracing::info!("shutting down: running jobs are re-queued");
        server.shutdown().await;
        Ok(())
    })
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}

/// A failure with its exit code.
struct Failure {
    message: String,
    code: u8,
}

fn invalid(message: impl Into<String>) -> Failure {
    Failure {
        message: message.into(),
        code: 2,
    }
}

fn unknown_preset(name: &str) -> Failure {
    invalid(format!(
        "unknown preset {name:?}; available: {}",
        presets::preset_names().join(", ")
    ))
}

fn run(
    scenario: Option<PathBuf>,
    preset: Option<String>,
    out: Option<PathBuf>,
    pretty: bool,
    summary_only: bool,
) -> Result<(), Failure> {
    let (scenario, source) = match (scenario, preset) {
        (_, Some(name)) => {
            let p = presets::preset(&name).ok_or_else(|| unknown_preset(&name))?;
            (p.scenario, format!("preset {name}"))
        }
        (Some(path), None) => {
            let text = std::fs::read_to_string(&path)
                .map_err(|e| invalid(format!("cannot read {}: {e}", path.display())))?;
            let mut s = coopsim_api::parse_scenario(&text)
                .map_err(|e| invalid(format!("invalid scenario {}:\n{e}", path.display())))?;
            let dir = path.parent().map(PathBuf::from).unwrap_or_default();
            read_urdf_files(&mut s, &dir)?;
            (s, path.display().to_string())
        }
        (None, None) => return Err(invalid("give a scenario file or --preset NAME")),
    };
    let sim = Simulation::new(&scenario)
        .map_err(|e| invalid(format!("invalid scenario {source}:\n{e}")))?;
    let mut bar = progress::Progress::stderr();
    let result = sim.run(&mut |t, d| {
        bar.update(t, d);
        true
    });
    bar.finish();
    let mut result = result.map_err(|e| Failure {
        message: format!("simulation of {source} failed: {e}"),
        code: 1,
    })?;
    for w in &result.warnings {
        eprintln!("warning: {w}");
    }
    if summary_only {
        result.series.clear();
    }
    write_result(&result, out, pretty)
}

/// Writes a result's JSON to `out` (stdout without it), indented with `pretty`.
fn write_result(
    result: &impl serde::Serialize,
    out: Option<PathBuf>,
    pretty: bool,
) -> Result<(), Failure> {
    let json = if pretty {
        serde_json::to_string_pretty(result)
    } else {
        serde_json::to_string(result)
    }
    .map_err(|e| Failure {
        message: format!("cannot serialise the result: {e}"),
        code: 1,
    })?;
    match out {
        Some(path) => std::fs::write(&path, json + "\n")
            .map_err(|e| invalid(format!("cannot write {}: {e}", path.display()))),
        None => {
            println!("{json}");
            Ok(())
        }
    }
}

/// `coopsim sweep`: plans the sweep as the job service does at submission, runs it here.
fn sweep(
    file: &std::path::Path,
    out: Option<PathBuf>,
    pretty: bool,
    lanes: usize,
    threads: Option<usize>,
    max_runs: usize,
) -> Result<(), Failure> {
    if ![1, 2, 4, 8].contains(&lanes) {
        return Err(invalid(format!(
            "--lanes must be 1, 2, 4 or 8, got {lanes}"
        )));
    }
    if threads == Some(0) {
        return Err(invalid("--threads must be at least 1"));
    }
    let text = std::fs::read_to_string(file)
        .map_err(|e| invalid(format!("cannot read {}: {e}", file.display())))?;
    let mut doc: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| invalid(format!("{} is not JSON: {e}", file.display())))?;
    let doc = match doc.get_mut("sweep") {
        Some(inner) => inner.take(),
        None => doc,
    };
    let spec: coopsim_api::SweepSpec = serde_json::from_value(doc)
        .map_err(|e| invalid(format!("invalid sweep {}: {e}", file.display())))?;
    let plan =
        coopsim_sim::sweep::plan_sweep(&spec, max_runs, coopsim_sim::sweep::Check::Submission)
            .map_err(|e| invalid(format!("invalid sweep {}:\n{e}", file.display())))?;
    let threads = threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let total = plan.len();
    let result = coopsim_sim::sweep::run_plan(&plan, lanes, threads, &|done| {
        if done == total || done.is_multiple_of(16) {
            eprint!("\r{done}/{total} runs");
        }
    });
    eprintln!(
        "\r{} runs: {} succeeded, {} failed, in {:.2} s ({lanes} lanes, {threads} threads)",
        result.runs, result.succeeded, result.failed, result.wall_time_s
    );
    write_result(&result, out, pretty)
}

/// Replaces every arm's `urdf_file` (relative to the scenario file's folder) by the
/// document it names. Only the command line reads files; the server refuses them.
fn read_urdf_files(s: &mut coopsim_api::Scenario, dir: &std::path::Path) -> Result<(), Failure> {
    for (i, arm) in s.arms.iter_mut().enumerate() {
        if let coopsim_api::ArmModelSpec::Urdf(u) = &mut arm.model
            && let Some(file) = u.urdf_file.take()
        {
            let path = dir.join(&file);
            let text = std::fs::read_to_string(&path).map_err(|e| {
                invalid(format!(
                    "/arms/{i}/model/urdf_file: cannot read {}: {e}",
                    path.display()
                ))
            })?;
            if u.urdf.is_some() || u.builtin.is_some() {
                return Err(invalid(format!(
                    "/arms/{i}/model: give one of \"urdf\", \"urdf_file\" or \"builtin\", not several"
                )));
            }
            u.urdf = Some(text);
        }
    }
    Ok(())
}

/// `coopsim urdf`: the link tree, and the arm of one chain.
fn show_urdf(
    file: PathBuf,
    base: Option<String>,
    tip: Option<String>,
    locked: Vec<String>,
) -> Result<(), Failure> {
    use coopsim_sim::model::urdf::{ChainSpec, UrdfRobot};
    let text = std::fs::read_to_string(&file)
        .map_err(|e| invalid(format!("cannot read {}: {e}", file.display())))?;
    let robot = UrdfRobot::parse(&text).map_err(|e| invalid(format!("{}: {e}", file.display())))?;
    println!(
        "robot {:?}: {} links, {} joints",
        robot.name,
        robot.links.len(),
        robot.joints.len()
    );
    let tree = robot.tree();
    fn print_tree(tree: &[(String, Option<String>)], robot: &UrdfRobot, link: &str, depth: usize) {
        let joint = robot.joints.iter().find(|j| j.child == link);
        let how = joint.map_or(String::new(), |j| {
            format!("  <- {} ({})", j.name, j.kind.name())
        });
        println!("{}{link}{how}", "  ".repeat(depth));
        for (child, _) in tree.iter().filter(|(_, p)| p.as_deref() == Some(link)) {
            print_tree(tree, robot, child, depth + 1);
        }
    }
    for root in robot.roots() {
        print_tree(&tree, &robot, root, 0);
    }
    let Some(tip) = tip else {
        println!(
            "(give --tip LINK, and --base LINK if not the root, to see the arm of that chain)"
        );
        return Ok(());
    };
    let mut locked_joints = std::collections::BTreeMap::new();
    for l in &locked {
        let (name, value) = l
            .split_once('=')
            .ok_or_else(|| invalid(format!("--lock {l:?}: expected NAME=VALUE")))?;
        let value: f64 = value
            .trim()
            .parse()
            .map_err(|_| invalid(format!("--lock {l:?}: {value:?} is not a number")))?;
        locked_joints.insert(name.trim().to_string(), value);
    }
    let spec = ChainSpec {
        base_link: base.as_deref(),
        tip_link: &tip,
        locked_joints: &locked_joints,
    };
    let frame = coopsim_sim::dynamics::spatial::Frame::IDENTITY;
    let arm = robot.chain(&spec, frame, frame).map_err(|e| {
        let e = e.at("", "urdf");
        invalid(format!(
            "{}: {}",
            e.field.trim_start_matches('/'),
            e.problem
        ))
    })?;
    let m = &arm.model;
    println!("\narm: {} joints", m.n);
    for j in 0..m.n {
        let limits = m.joints[j]
            .limits
            .map_or("no limits".to_string(), |[lo, hi]| format!("[{lo}, {hi}]"));
        let effort = m.torque_limits.map_or(f64::INFINITY, |t| t[j]);
        println!(
            "  {:>2} {:<24} {:<9} {limits:<24} effort {effort}  damping {}  body mass {:.4} kg ({})",
            j + 1,
            m.joint_names[j],
            m.joints[j].kind.as_str(),
            arm.damping[j],
            m.bodies[j].mass,
            m.body_name(j)
        );
    }
    for w in &arm.warnings {
        println!("warning: {w}");
    }
    Ok(())
}

fn list_presets(name: Option<String>) -> Result<(), Failure> {
    match name {
        Some(name) => {
            let p = presets::preset(&name).ok_or_else(|| unknown_preset(&name))?;
            let json = serde_json::to_string_pretty(&p.scenario).map_err(|e| Failure {
                message: format!("cannot serialise the preset: {e}"),
                code: 1,
            })?;
            println!("{json}");
        }
        None => {
            for p in presets::presets() {
                println!("{:<32} {}\n{:<32} {}\n", p.name, p.title, "", p.description);
            }
        }
    }
    Ok(())
}

fn json_out(value: &impl serde::Serialize) -> Result<(), Failure> {
    let json = serde_json::to_string_pretty(value).map_err(|e| Failure {
        message: format!("cannot serialise: {e}"),
        code: 1,
    })?;
    // Written with writeln!, not println!: a closed pipe (`coopsim lab … | head`) ends
    // the output quietly instead of panicking.
    use std::io::Write;
    match writeln!(std::io::stdout().lock(), "{json}") {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(Failure {
            message: format!("cannot write the output: {e}"),
            code: 1,
        }),
        _ => Ok(()),
    }
}

/// `coopsim lab ...`.
fn lab(command: LabCommand) -> Result<(), Failure> {
    use coopsim_server::labs as class_labs;
    use coopsim_sim::labs;
    let load = |arg: &str| class_labs::lab_from_arg(arg).map_err(invalid);
    let seed_of = |who: &Who| match (&who.student, who.seed) {
        (Some(s), _) => (labs::seed_of(s), Some(labs::student_id(s).to_string())),
        (None, Some(seed)) => (seed, None),
        (None, None) => (0, None),
    };
    match command {
        LabCommand::List => {
            for l in labs::labs() {
                println!(
                    "{:<26} {} ({}-{} min; equations {})",
                    l.id,
                    l.title,
                    l.minutes[0],
                    l.minutes[1],
                    l.equations.join(", ")
                );
            }
            Ok(())
        }
        LabCommand::Show { lab } => json_out(&load(&lab)?),
        LabCommand::Variant { lab, who } => {
            let l = load(&lab)?;
            let (seed, student) = seed_of(&who);
            let v = labs::variant(&l, seed, student.as_deref())
                .map_err(|e| invalid(format!("lab {}: {e}", l.id)))?;
            json_out(&v)
        }
        LabCommand::Answers { lab, who } => {
            let l = load(&lab)?;
            let (seed, _) = seed_of(&who);
            let (_, a) = labs::answers_of(&l, seed).map_err(|e| Failure {
                message: format!("lab {}, seed {seed}: {e}", l.id),
                code: 1,
            })?;
            json_out(&a)
        }
        LabCommand::Sheet { lab, students, out } => {
            let l = load(&lab)?;
            let name = students.display().to_string();
            let text = std::fs::read_to_string(&students)
                .map_err(|e| invalid(format!("cannot read {name}: {e}")))?;
            let lines: Vec<(usize, String)> = text
                .lines()
                .enumerate()
                .map(|(i, s)| (i + 1, labs::student_id(s).to_string()))
                .filter(|(_, s)| !s.is_empty() && !s.starts_with('#'))
                .collect();
            let ids: Vec<String> = lines.iter().map(|(_, s)| s.clone()).collect();
            let ids = class_labs::check_students(&ids).map_err(|(i, p)| {
                let line = i.and_then(|i| lines.get(i)).map_or(0, |(n, _)| *n);
                invalid(format!("{name}: line {line}: {p}"))
            })?;
            let t0 = std::time::Instant::now();
            let mut rows = Vec::with_capacity(ids.len());
            for (i, s) in ids.iter().enumerate() {
                eprintln!("{}/{}: {s}", i + 1, ids.len());
                let (status, error, values, answers) =
                    match class_labs::student_answers(&l, s, &mut |_| true) {
                        Ok((v, a)) => {
                            (coopsim_api::JobStatus::Succeeded, None, v.values, a.answers)
                        }
                        Err(e) => {
                            eprintln!("warning: {s}: {e}");
                            let values = labs::variant(&l, labs::seed_of(s), None)
                                .map(|v| v.values)
                                .unwrap_or_default();
                            (
                                coopsim_api::JobStatus::Failed,
                                Some(e.0),
                                values,
                                Default::default(),
                            )
                        }
                    };
                rows.push(class_labs::LabClassRow {
                    index: i as u32,
                    student: s.clone(),
                    seed: labs::seed_of(s),
                    values,
                    status,
                    error,
                    answers,
                });
            }
            let sheet = class_labs::class_sheet(&l, rows, t0.elapsed().as_secs_f64());
            let csv = class_labs::sheet_csv(&sheet).map_err(|e| Failure {
                message: format!("cannot write the sheet: {e}"),
                code: 1,
            })?;
            match out {
                Some(path) => std::fs::write(&path, csv)
                    .map_err(|e| invalid(format!("cannot write {}: {e}", path.display()))),
                None => {
                    print!("{csv}");
                    Ok(())
                }
            }
        }
        LabCommand::Grade {
            lab,
            sheet,
            progress,
            json,
        } => {
            let l = load(&lab)?;
            let sheet_name = sheet.display().to_string();
            let text = std::fs::read_to_string(&sheet)
                .map_err(|e| invalid(format!("cannot read {sheet_name}: {e}")))?;
            let entries = class_labs::read_sheet(&l, &sheet_name, &text).map_err(invalid)?;
            let mut graded = Vec::new();
            let mut bad = 0;
            for p in &progress {
                let name = p.display().to_string();
                let one = std::fs::read_to_string(p)
                    .map_err(|e| format!("cannot read {name}: {e}"))
                    .and_then(|text| class_labs::read_progress(&name, &text))
                    .and_then(|pr| class_labs::grade_progress(&l, &entries, &name, &pr));
                match one {
                    Ok(g) => {
                        for w in &g.warnings {
                            eprintln!("warning: {w}");
                        }
                        graded.push(g);
                    }
                    Err(e) => {
                        eprintln!("error: {e}");
                        bad += 1;
                    }
                }
            }
            if json {
                let grades: Vec<&coopsim_api::LabGrade> = graded.iter().map(|g| &g.grade).collect();
                json_out(&grades)?;
            } else {
                print!("{}", class_labs::grade_table(&l, &graded));
            }
            if bad > 0 {
                return Err(invalid(format!(
                    "{bad} of the {} progress files could not be graded (see above)",
                    progress.len()
                )));
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Command::Run {
            scenario,
            preset,
            out,
            pretty,
            summary_only,
        } => run(scenario, preset, out, pretty, summary_only),
        Command::Sweep {
            file,
            out,
            pretty,
            lanes,
            threads,
            max_runs,
        } => sweep(&file, out, pretty, lanes, threads, max_runs),
        Command::Presets { name } => list_presets(name),
        Command::Urdf {
            file,
            base,
            tip,
            locked,
        } => show_urdf(file, base, tip, locked),
        Command::Serve(args) => serve(args),
        Command::Lab { command } => lab(command),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
