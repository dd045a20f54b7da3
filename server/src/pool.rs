//! The simulation threads: a fixed pool of `workers` OS threads, apart from the async
//! executor and from the blocking pool that serves database calls. On Linux they run at
//! a lower scheduling priority (nice 19, the lowest), so that API requests stay fast while every
//! worker is busy: simulations are batch work, a status request is interactive.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};

type Task = Box<dyn FnOnce() + Send + 'static>;

pub struct SimPool {
    tx: Mutex<mpsc::Sender<Task>>,
}

/// Niceness of the simulation threads (Linux).
pub const SIM_NICE: i32 = 19;

fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: setpriority(PRIO_PROCESS, 0, n) changes the calling thread's nice value
    // (Linux threads have their own); no memory is touched.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, SIM_NICE);
    }
}

impl SimPool {
    pub fn new(workers: usize) -> SimPool {
        let (tx, rx) = mpsc::channel::<Task>();
        let rx = Arc::new(Mutex::new(rx));
        for i in 0..workers.max(1) {
            let rx = rx.clone();
            std::thread::Builder::new()
                .name(format!("coopsim-sim-{i}"))
                .spawn(move || {
                    lower_priority();
                    loop {
                        let task = match rx.lock() {
                            Ok(guard) => guard.recv(),
                            Err(_) => return,
                        };
                        match task {
                            Ok(task) => task(),
                            Err(_) => return, // the pool was dropped
                        }
                    }
                })
                .expect("spawn a simulation thread");
        }
        SimPool { tx: Mutex::new(tx) }
    }

    /// Runs `f` on a simulation thread; the result comes back through the future.
    /// Panics inside `f` must be caught by `f` (the callers do).
    pub async fn run<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, String> {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let task: Task = Box::new(move || {
            let _ = tx.send(f());
        });
        self.tx
            .lock()
            .map_err(|_| "simulation pool poisoned".to_string())?
            .send(task)
            .map_err(|_| "simulation pool stopped".to_string())?;
        rx.await.map_err(|_| "simulation thread died".to_string())
    }
}
