//! `coopsim serve` as a child process (the real binary): started on an ephemeral port,
//! its address read from its log, killed when dropped.

use super::WAIT;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

pub struct Proc {
    pub child: Child,
    /// `http://127.0.0.1:PORT`.
    pub base: String,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `coopsim serve --addr 127.0.0.1:0 --workers 1` with `args` and `env` (logging at
/// `warn`), once it has announced its address; what it logs before that is echoed.
pub fn serve(args: &[&std::ffi::OsStr], env: &[(&str, &str)]) -> Proc {
    let mut child = Command::new(env!("CARGO_BIN_EXE_coopsim"))
        .args(["serve", "--addr", "127.0.0.1:0", "--workers", "1"])
        .args(args)
        .envs(env.iter().copied())
        .env("COOPSIM_LOG", "warn")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if !sent && let Some(rest) = line.strip_prefix("coopsim serving on ") {
                let url = rest.split_whitespace().next().unwrap().to_string();
                tx.send(url).unwrap();
                sent = true;
            } else if !sent {
                eprintln!("instance: {line}");
            }
        }
    });
    let base = rx
        .recv_timeout(WAIT)
        .expect("the server announces its address");
    Proc { child, base }
}
