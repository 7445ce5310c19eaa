//! Where a solver process's time went, for its summary: a type the solver libraries take
//! without the transport.

/// Where a solver's time went during a session (its `summary.json`, `"session"`): `busy` from
/// the end of each wait (or notification) to the next publication, i.e. computing and writing
/// its messages; `notify` waking their readers; `waiting` for the coupler's commands and the
/// other solver's messages. Summed over the session's steps, `busy` is the solver's share of the
/// coupled step's critical path.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Timing {
    pub busy_seconds: f64,
    pub notify_seconds: f64,
    pub waiting_seconds: f64,
}
