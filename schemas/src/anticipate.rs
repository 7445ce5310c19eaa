//! Waiting for a peer without paying the wake-up of an idle core (docs/protocol.md, "Waiting").
//!
//! A participant that sleeps on its event listener for the milliseconds a peer computes lets its
//! core go idle, and on a virtual machine waking an idle core costs tens of microseconds at the
//! median and up to milliseconds in the tail (measured in docs/performance.md), against a few
//! for a core that polls. A coupled step has five such hand-overs on its critical path. Spinning for the
//! whole wait would burn a core that a computing process may need (three processes, two cores).
//!
//! A coupled step repeats the same waits in the same order, so each wait is keyed by its position
//! in the cycle, and its length is predicted from the last [`HISTORY`] waits at that position:
//! sleep until [`LEAD`] before the shortest of them, then poll without sleeping for at most
//! [`SPIN`], then sleep again. A prediction that is early costs at most [`SPIN`] of one core; one
//! that is late (the message arrives while sleeping) costs the ordinary wake-up. Only timing
//! depends on this, never a result.

use std::time::{Duration, Instant};

/// Waits remembered per position.
pub const HISTORY: usize = 8;
/// How long before the predicted arrival the sleep ends: more than the wake-up from a timed sleep
/// on an idle core (≈ 90 µs here, plus the kernel's 50 µs timer slack).
pub const LEAD: Duration = Duration::from_micros(300);
/// Longest poll without sleeping in one wait.
pub const SPIN: Duration = Duration::from_micros(1000);
/// Positions remembered in a step's cycle of waits (a solver has at most four).
const POSITIONS: usize = 8;

/// What to do next while waiting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plan {
    /// Sleep on the listener for at most this long (a message wakes it earlier).
    Sleep(Duration),
    /// Check for the message again without sleeping.
    Spin,
}

/// Recent wait lengths at each position of the step's cycle of waits.
#[derive(Clone, Debug, Default)]
pub struct Anticipation {
    recent: Vec<Vec<Duration>>,
}

impl Anticipation {
    /// The plan for a wait at `position` that began `elapsed` ago; `idle` is how long to sleep
    /// when nothing is predicted (the caller's liveness check interval).
    pub fn plan(&self, position: usize, elapsed: Duration, idle: Duration) -> Plan {
        let Some(shortest) = self.recent.get(position).and_then(|r| r.iter().min()) else {
            return Plan::Sleep(idle);
        };
        let spin_from = shortest.saturating_sub(LEAD);
        if elapsed < spin_from {
            Plan::Sleep((spin_from - elapsed).min(idle))
        } else if elapsed < spin_from + SPIN {
            Plan::Spin
        } else {
            Plan::Sleep(idle)
        }
    }

    /// Remembers that the wait at `position` lasted `waited`.
    pub fn record(&mut self, position: usize, waited: Duration) {
        if position >= POSITIONS {
            return;
        }
        if self.recent.len() <= position {
            self.recent.resize(position + 1, Vec::new());
        }
        let r = &mut self.recent[position];
        if r.len() == HISTORY {
            r.remove(0);
        }
        r.push(waited);
    }
}

/// A participant's waits: their recent lengths by position, and when the last one ended. A wait
/// is timed from its origin, the later of the participant's last publication and the end of its
/// previous wait: the peer reacts from then on, however long the participant then takes to wake
/// its readers or to begin waiting.
#[derive(Clone, Debug)]
pub struct Waits {
    anticipation: Anticipation,
    ended: Instant,
}

impl Default for Waits {
    fn default() -> Self {
        Self { anticipation: Anticipation::default(), ended: Instant::now() }
    }
}

impl Waits {
    /// The origin of a wait that begins now, given the participant's last publication.
    pub fn origin(&self, published: Instant) -> Instant {
        published.max(self.ended)
    }

    /// The plan for the wait at `position` timed from `origin` ([`Anticipation::plan`]).
    pub fn plan(&self, position: usize, origin: Instant, idle: Duration) -> Plan {
        self.anticipation.plan(position, origin.elapsed(), idle)
    }

    /// The wait at `position` timed from `origin` has just ended.
    pub fn ended(&mut self, position: usize, origin: Instant) {
        self.ended = Instant::now();
        self.anticipation.record(position, self.ended - origin);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDLE: Duration = Duration::from_millis(100);
    fn ms(x: f64) -> Duration {
        Duration::from_secs_f64(x * 1e-3)
    }

    #[test]
    fn an_unknown_wait_sleeps_until_woken() {
        assert_eq!(Anticipation::default().plan(0, Duration::ZERO, IDLE), Plan::Sleep(IDLE));
        let mut a = Anticipation::default();
        a.record(1, ms(3.0));
        assert_eq!(a.plan(0, Duration::ZERO, IDLE), Plan::Sleep(IDLE));
        assert_eq!(a.plan(POSITIONS + 1, Duration::ZERO, IDLE), Plan::Sleep(IDLE));
    }

    #[test]
    fn a_known_wait_sleeps_until_lead_before_the_shortest_then_spins_then_sleeps() {
        let mut a = Anticipation::default();
        for w in [4.0, 3.0, 5.0] {
            a.record(2, ms(w));
        }
        assert_eq!(a.plan(2, Duration::ZERO, IDLE), Plan::Sleep(ms(3.0) - LEAD));
        assert_eq!(a.plan(2, ms(1.0), IDLE), Plan::Sleep(ms(2.0) - LEAD));
        assert_eq!(a.plan(2, ms(3.0) - LEAD, IDLE), Plan::Spin);
        assert_eq!(a.plan(2, ms(3.0) - LEAD + SPIN - ms(0.001), IDLE), Plan::Spin);
        assert_eq!(a.plan(2, ms(3.0) - LEAD + SPIN, IDLE), Plan::Sleep(IDLE));
        // A sleep never exceeds the liveness interval.
        assert_eq!(a.plan(2, Duration::ZERO, ms(1.0)), Plan::Sleep(ms(1.0)));
    }

    #[test]
    fn a_short_wait_spins_at_once_and_old_waits_are_forgotten() {
        let mut a = Anticipation::default();
        a.record(0, ms(0.1));
        assert_eq!(a.plan(0, Duration::ZERO, IDLE), Plan::Spin);
        for _ in 0..HISTORY {
            a.record(0, ms(4.0));
        }
        assert_eq!(a.plan(0, Duration::ZERO, IDLE), Plan::Sleep(ms(4.0) - LEAD));
    }

    #[test]
    fn a_wait_is_timed_from_the_later_of_the_last_publication_and_the_previous_wait() {
        let mut waits = Waits::default();
        let before = Instant::now() - ms(5.0);
        let origin = waits.origin(before);
        assert!(origin > before, "a wait that ended after the publication is the origin");
        waits.ended(1, origin);
        let after = Instant::now() + ms(1.0);
        assert_eq!(waits.origin(after), after);
        assert!(matches!(waits.plan(1, after, IDLE), Plan::Spin), "the recorded wait was shorter than the lead");
    }
}
