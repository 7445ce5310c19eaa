//! A solver's side of the protocol (docs/protocol.md): connect (ports, heartbeat, READY, wait for
//! START), then wait for commands and for the other solver's messages while watching for an
//! ABORT and for the coupler's death, and report DONE or FAILED at the end. A solver adapter is
//! its physics between these calls.

use crate::anticipate::{Plan, Waits};
use crate::protocol::{Command, Role, Status, COMMAND_ABORT, COMMAND_START, PROTOCOL_VERSION, STATUS_DONE, STATUS_FAILED, STATUS_READY};
use crate::timing::Timing;
use crate::transport::{Heartbeat, Interrupted, Link, TransportError};
use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

/// How often a waiting solver checks that its coupler is alive: a dead coupler is noticed
/// within this interval (well under the one second of the liveness contract).
pub const POLL: Duration = Duration::from_millis(100);

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("the coupler (pid {0}) is gone")]
    CouplerGone(u32),
    #[error("interrupted by a signal (SIGINT or SIGTERM)")]
    Interrupted,
    #[error("the coupler aborted the run")]
    Aborted,
    #[error("no START command from the coupler within {0:?}")]
    StartTimeout(Duration),
    #[error("protocol error: {0}")]
    Protocol(String),
}

impl From<Interrupted> for SessionError {
    fn from(_: Interrupted) -> Self {
        SessionError::Interrupted
    }
}

/// An open session of one solver in run `run`.
pub struct Session {
    pub link: Link,
    /// The coupler's START command (disk count, α, the coupler's pid).
    pub start: Command,
    _heartbeat: Heartbeat,
    /// Recent waits, keyed by position in the step: 0 for a command, 1 + k for the k-th
    /// message awaited since the last command; and the time spent waiting in all.
    waits: RefCell<Waits>,
    position: Cell<usize>,
    waiting: Cell<Duration>,
}

impl Session {
    /// Opens the run's ports, starts the heartbeat, reports READY with the solver's disk and
    /// node counts, and waits up to `timeout` for the coupler's START (a wrong protocol version
    /// in it is an error). A failure after READY is reported to the coupler as FAILED.
    pub fn connect(run: &str, role: Role, disk_count: u32, node_count: u32, description: &str, timeout: Duration) -> Result<Self, SessionError> {
        let link = Link::open(run, role)?;
        let heartbeat = Heartbeat::start(run, role)?;
        let mut ready = Status::new(role, STATUS_READY, 0, description);
        ready.disk_count = disk_count;
        ready.node_count = node_count;
        link.send_status(ready)?;
        Self::await_start(link, heartbeat, timeout).map_err(|(link, e)| {
            let _ = link.send_status(Status::new(role, STATUS_FAILED, 0, &e.to_string()));
            e
        })
    }

    /// Waits for START after READY; on failure returns the link (to report FAILED on it).
    fn await_start(link: Link, heartbeat: Heartbeat, timeout: Duration) -> Result<Self, (Link, SessionError)> {
        let deadline = Instant::now() + timeout;
        let start = loop {
            match link.receive_command() {
                Ok(Some(command)) => break command,
                Ok(None) => {}
                Err(e) => return Err((link, e.into())),
            }
            if Instant::now() >= deadline {
                return Err((link, SessionError::StartTimeout(timeout)));
            }
            if link.wait(POLL).is_err() {
                return Err((link, SessionError::Interrupted));
            }
        };
        if start.protocol_version != PROTOCOL_VERSION {
            return Err((link, SessionError::Protocol(format!("the coupler speaks protocol version {}, this solver {PROTOCOL_VERSION}", start.protocol_version))));
        }
        match start.kind {
            COMMAND_START => Ok(Self { link, start, _heartbeat: heartbeat, waits: RefCell::default(), position: Cell::new(1), waiting: Cell::new(Duration::ZERO) }),
            COMMAND_ABORT => Err((link, SessionError::Aborted)),
            kind => Err((link, SessionError::Protocol(format!("expected the START command (kind {COMMAND_START}), got kind {kind}")))),
        }
    }

    /// The coupler's next command; an ABORT is [`SessionError::Aborted`].
    pub fn next_command(&self) -> Result<Command, SessionError> {
        let command = self.poll(0, |link| link.receive_command())?;
        self.position.set(1);
        match command.kind {
            COMMAND_ABORT => Err(SessionError::Aborted),
            _ => Ok(command),
        }
    }

    /// Waits for `what` (e.g. `|l| l.receive_forces()`); a command arriving before it is an
    /// ABORT or a protocol error naming `label`. (A message sent before a command is always
    /// delivered before it: the coupler sends a command only after receiving what precedes it.)
    pub fn wait_for<T>(&self, label: &str, mut take: impl FnMut(&Link) -> Result<Option<T>, TransportError>) -> Result<T, SessionError> {
        let link = &self.link;
        let position = self.position.get();
        self.position.set(position + 1);
        self.poll(
            position,
            |_| {
                if let Some(value) = take(link)? {
                    return Ok(Some(Ok(value)));
                }
                Ok(link.receive_command()?.map(Err))
            })?
        .or_else(|command| match command.kind {
            COMMAND_ABORT => Err(SessionError::Aborted),
            kind => Err(SessionError::Protocol(format!("command of kind {kind} for step {} while waiting for {label}", command.step))),
        })
    }

    /// Waits until `take` yields, as [`crate::anticipate`] plans for a wait at `position`:
    /// asleep on the wake listener, or polling shortly before the message is due. The coupler
    /// is checked every [`POLL`].
    fn poll<T>(&self, position: usize, mut take: impl FnMut(&Link) -> Result<Option<T>, TransportError>) -> Result<T, SessionError> {
        let origin = self.waits.borrow().origin(self.link.published());
        let begin = Instant::now();
        let mut checked = begin;
        loop {
            if let Some(value) = take(&self.link)? {
                self.waits.borrow_mut().ended(position, origin);
                self.waiting.set(self.waiting.get() + begin.elapsed());
                self.link.mark_ready();
                return Ok(value);
            }
            let plan = self.waits.borrow().plan(position, origin, POLL);
            match plan {
                Plan::Spin => std::thread::yield_now(),
                Plan::Sleep(timeout) => {
                    self.link.wait(timeout)?;
                }
            }
            if checked.elapsed() >= POLL {
                checked = Instant::now();
                if !alive(self.start.coupler_pid) {
                    return Err(SessionError::CouplerGone(self.start.coupler_pid));
                }
            }
        }
    }

    /// Where the session's time went so far.
    pub fn timing(&self) -> Timing {
        let (busy, notify) = self.link.publishing();
        Timing { busy_seconds: busy.as_secs_f64(), notify_seconds: notify.as_secs_f64(), waiting_seconds: self.waiting.get().as_secs_f64() }
    }

    /// Reports a clean end after step `step`.
    pub fn done(&self, step: u64, text: &str) -> Result<(), SessionError> {
        Ok(self.link.send_status(Status::new(self.link.role, STATUS_DONE, step, text))?)
    }

    /// Reports a failure (best effort: the coupler may be gone).
    pub fn failed(&self, step: u64, text: &str) {
        let _ = self.link.send_status(Status::new(self.link.role, STATUS_FAILED, step, text));
    }
}

/// A number of seconds from a command line (`--startup-timeout 60`): finite and ≥ 0.
pub fn parse_seconds(text: &str) -> Result<Duration, String> {
    let seconds: f64 = text.parse().map_err(|e| format!("`{text}`: {e}"))?;
    Duration::try_from_secs_f64(seconds).map_err(|_| format!("expected a finite number of seconds ≥ 0, got {text}"))
}

/// Whether process `pid` runs: `/proc/<pid>/stat` exists and its state is not zombie (Z),
/// dead (X) or stopped (T, t: a stopped process answers nothing). Linux.
pub fn alive(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // The state follows the command name, which is in parentheses and may contain spaces.
    let state = stat.rsplit_once(')').and_then(|(_, rest)| rest.trim_start().chars().next());
    !matches!(state, None | Some('Z' | 'X' | 'T' | 't'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_alive_and_a_reaped_child_is_not() {
        assert!(alive(std::process::id()));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        assert!(!alive(pid));
    }
}
