//! The solver processes of a run: launched as children or started by hand, watched for death
//! and silence, and stopped. The liveness contract (docs/protocol.md): a solver that exits,
//! becomes a zombie, is stopped, or — after the handshake and until it reports DONE — sends
//! neither a message nor a heartbeat for [`SILENCE`] is reported within one second.

use schemas::protocol::Role;
use schemas::session::alive;
use schemas::transport::{Interrupted, Link, HEARTBEAT_EVENT};
use std::path::{Path, PathBuf};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// A solver that has sent nothing (not even a heartbeat, every 200 ms) for this long is taken
/// as hung.
pub const SILENCE: Duration = Duration::from_millis(900);

/// How long a solver may take to write its last files after FINISH before it is killed.
pub const FINISH_GRACE: Duration = Duration::from_secs(30);
/// How long it may take to exit after an ABORT.
pub const ABORT_GRACE: Duration = Duration::from_millis(500);
/// Longest sleep on the listener between two checks of the solvers.
pub const WATCH: Duration = Duration::from_millis(100);

/// How long a child that looks dead may take to become reapable (see [`Solver::reap_within`]).
const REAP_GRACE: Duration = Duration::from_millis(200);

/// How much the coupler raises its own nice value once the solvers are running ([`yield_cores`]).
pub const COUPLER_NICE: i32 = 10;

/// Lowers the calling thread's priority by [`COUPLER_NICE`], for the rest of the process's life.
///
/// The coupler wakes for every message the solvers exchange, to record it, and compresses each
/// step's log while they compute: at the solvers' priority its wake-ups would preempt a
/// computing solver when there are fewer cores than processes (measured in
/// docs/performance.md). Raising a priority again needs privilege, so the dry comparison that
/// the coupler runs in its own process after the run keeps nice +10 too.
pub fn yield_cores() {
    // SAFETY: nice(2) only changes the scheduling weight; its result (the new nice value, or −1
    // with errno, which only raising a priority can set) is not needed.
    unsafe {
        libc::nice(COUPLER_NICE);
    }
}

/// One solver of the run.
pub struct Solver {
    pub role: Role,
    /// The launched process; `None` when started by hand.
    child: Option<Child>,
    /// Its process id (from the child, or from its READY status).
    pub pid: Option<u32>,
    pub last_heard: Instant,
    /// It reported DONE: its exit is expected.
    pub finished: bool,
}

/// Why a solver is no longer taking part.
#[derive(Clone, Debug, PartialEq)]
pub enum Gone {
    Exited(ExitStatus),
    Vanished,
    Silent(Duration),
}

impl std::fmt::Display for Gone {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Gone::Exited(status) => write!(f, "exited ({})", describe(*status)),
            Gone::Vanished => write!(f, "is gone (no such process, zombie or stopped)"),
            Gone::Silent(t) => write!(f, "stopped answering (nothing for {:.1} s)", t.as_secs_f64()),
        }
    }
}

impl Solver {
    /// Launches `program args…`, its output going to this process's; restricted to `cpu` from
    /// its start when given ([`crate::placement`]), so that every thread it starts inherits it.
    pub fn launch(role: Role, program: &Path, args: &[String], cpu: Option<usize>) -> std::io::Result<Self> {
        let mut command = Command::new(program);
        command.args(args);
        if let Some(cpu) = cpu {
            let set = crate::placement::cpu_set(&[cpu]);
            // SAFETY: the closure runs between fork and exec and only makes one
            // async-signal-safe system call, sched_setaffinity(2), on a set built before the fork.
            unsafe {
                command.pre_exec(move || crate::placement::pin(&set));
            }
        }
        let child = command.spawn()?;
        Ok(Self { role, pid: Some(child.id()), child: Some(child), last_heard: Instant::now(), finished: false })
    }

    /// A solver the user starts by hand (its pid comes with its READY).
    pub fn by_hand(role: Role) -> Self {
        Self { role, child: None, pid: None, last_heard: Instant::now(), finished: false }
    }

    /// `Some(why)` when the solver is gone or silent (silence counts only when `watch_silence`:
    /// not during its start-up).
    pub fn check(&mut self, watch_silence: bool) -> Option<Gone> {
        if let Some(child) = self.child.as_mut() {
            if let Ok(Some(status)) = child.try_wait() {
                return Some(Gone::Exited(status));
            }
        }
        if let Some(pid) = self.pid {
            if !alive(pid) {
                return Some(self.reap_within(REAP_GRACE).map_or(Gone::Vanished, Gone::Exited));
            }
        }
        let quiet = self.last_heard.elapsed();
        (watch_silence && quiet > SILENCE).then_some(Gone::Silent(quiet))
    }

    /// The exit status of a launched child that can be reaped within `grace`. A multi-threaded
    /// process whose main thread has exited shows as a zombie while its other threads still wind
    /// down, and only then can it be reaped: waiting for that reports its exit code rather than
    /// "gone". A stopped process, or one started by hand, gives `None`.
    fn reap_within(&mut self, grace: Duration) -> Option<ExitStatus> {
        let child = self.child.as_mut()?;
        let deadline = Instant::now() + grace;
        loop {
            match child.try_wait() {
                Ok(Some(status)) => return Some(status),
                Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
                _ => return None,
            }
        }
    }

    /// Waits up to `grace` for the process to exit on its own, then kills it; always reaps a
    /// child, so that no zombie or orphan is left.
    pub fn stop(&mut self, grace: Duration) -> Option<String> {
        if let Some(status) = self.reap_within(grace) {
            return Some(describe(status));
        }
        let child = self.child.as_mut()?;
        let _ = child.kill();
        child.wait().ok().map(|s| format!("killed after {grace:?}: {}", describe(s)))
    }
}

/// Sleeps on the coupler's listener for at most `timeout`, noting the solvers' heartbeats that
/// wake it.
pub fn sleep(link: &Link, solvers: &mut [Solver], timeout: Duration) -> Result<(), Interrupted> {
    for id in link.wait(timeout)? {
        let role = id.checked_sub(HEARTBEAT_EVENT).and_then(|r| Role::from_u32(r as u32));
        if let Some(s) = solvers.iter_mut().find(|s| Some(s.role) == role) {
            s.last_heard = Instant::now();
        }
    }
    Ok(())
}

/// The first solver that has not reported DONE and is gone or silent (silence only once the
/// handshake is done).
pub fn first_gone(solvers: &mut [Solver], handshake_done: bool) -> Option<(usize, Gone)> {
    solvers.iter_mut().enumerate().filter(|(_, s)| !s.finished).find_map(|(k, s)| s.check(handshake_done).map(|why| (k, why)))
}

/// When a solver was found gone: during the handshake, or at a step — before its DONE when it
/// exited cleanly without one.
pub fn when_gone(why: &Gone, handshake_done: bool, step: u64) -> String {
    match why {
        _ if !handshake_done => "during the handshake".to_string(),
        Gone::Exited(status) if status.success() => format!("before DONE at step {step}"),
        _ => format!("at step {step}"),
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("killed by signal {signal}"),
        _ => "unknown status".to_string(),
    }
}

/// Folder of the solver binaries: `GRAINFLOW_BIN_DIR`, else the coupler's own folder (cargo puts
/// `granular`, `fluid` and `coupler` side by side in `target/<profile>/`).
pub fn bin_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("GRAINFLOW_BIN_DIR") {
        return PathBuf::from(dir);
    }
    std::env::current_exe().ok().and_then(|p| p.parent().map(Path::to_path_buf)).unwrap_or_default()
}
