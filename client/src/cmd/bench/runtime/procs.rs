//! The bench's child processes (daemon, frame source, echo): spawned with their output in
//! log files, checked for early death, stopped with SIGTERM (SIGKILL after a grace period),
//! and never left behind (Drop kills what is still running).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

pub struct Child {
    name: String,
    child: std::process::Child,
    log: PathBuf,
    stopped: Option<ExitStatus>,
}

impl Child {
    /// Spawns `cmd` with stdout and stderr going to `<log_dir>/<name>.log`.
    pub fn spawn(name: &str, mut cmd: Command, log_dir: &Path) -> anyhow::Result<Self> {
        let log = log_dir.join(format!("{name}.log"));
        let out = File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let err = out.try_clone().context("duplicating a log handle")?;
        cmd.stdin(Stdio::null()).stdout(out).stderr(err);
        // iceoryx2 prints a notice per process without a config file; keep the logs readable.
        cmd.env("IOX2_LOG_LEVEL", "error");
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {name} ({:?})", cmd.get_program()))?;
        Ok(Child {
            name: name.to_string(),
            child,
            log,
            stopped: None,
        })
    }

    /// An error (with the end of the child's log) when it has already exited.
    pub fn ensure_running(&mut self) -> anyhow::Result<()> {
        if let Some(status) = self.child.try_wait().context("polling a child")? {
            bail!(
                "{} exited early ({status}); end of {}:\n{}",
                self.name,
                self.log.display(),
                log_tail(&self.log)
            );
        }
        Ok(())
    }

    /// SIGTERM, then up to `grace` for a clean exit, then SIGKILL. Returns the exit status.
    pub fn stop(&mut self, grace: Duration) -> anyhow::Result<ExitStatus> {
        if let Some(s) = self.stopped {
            return Ok(s);
        }
        if self.child.try_wait()?.is_none() {
            // SAFETY: kill(2) on our own child's pid; the worst case is ESRCH if it just exited.
            unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
            let until = Instant::now() + grace;
            while Instant::now() < until && self.child.try_wait()?.is_none() {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        if self.child.try_wait()?.is_none() {
            let _ = self.child.kill();
        }
        let status = self.child.wait().context("waiting for a child")?;
        self.stopped = Some(status);
        Ok(status)
    }

    pub fn log_path(&self) -> &Path {
        &self.log
    }

    /// The resident set size of the running child (VmRSS of /proc/<pid>/status), KiB.
    pub fn rss_kib(&self) -> Option<u64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).ok()?;
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        if self.stopped.is_none() {
            let _ = self.stop(Duration::from_secs(2));
        }
    }
}

/// The last ~20 lines of a log file.
pub fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(20)..].join("\n")
}

/// A binary installed next to the running `viservo` (how cargo and packages lay them out).
pub fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("locating the running executable")?;
    let dir = me
        .parent()
        .context("the running executable has no directory")?;
    let path = dir.join(name);
    if !path.is_file() {
        bail!(
            "{} not found next to {} (build it: cargo build --release -p viservo-daemon), or pass --daemon PATH",
            path.display(),
            me.display()
        );
    }
    Ok(path)
}
