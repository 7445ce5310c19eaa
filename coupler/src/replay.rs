//! `coupler replay LOG --solver granular|fluid [--check] [--out DIR]`: runs one solver alone,
//! fed with the recorded messages of the coupler and of the other solver, and with `--check`
//! compares every message it publishes with the recorded one, bit for bit.
//!
//! # What it needs
//!
//! Only the log: its metadata holds the resolved scene and the protocol version
//! ([`schemas::record::RunMetadata`]), and its attachments the scene's input files (a packing,
//! a gmsh mesh), which the replay writes under `<out>/inputs/` and points the scene at. [`Log::open`] refuses a log of
//! another protocol version, a corrupted record or chunk (both naming the file).
//!
//! The solver's input files are written as a normal run writes them
//! ([`crate::drive`]'s `write_inputs`) under `--out` (default `out/replay-<scene name>`), and
//! the real solver binary is launched with the same command line as in a run, with a new run
//! id: its outputs (`<out>/<role>/summary.json`, `<out>/vtk/`) never overwrite the recorded
//! run's.
//!
//! # The other side
//!
//! This process plays the coupler and the other solver. It opens a [`Link`] as
//! [`Role::Coupler`] (commands out; status, particles, forces and porosity in) and, for an
//! immersed run, a second one with the other solver's role, to publish that solver's recorded
//! messages (particles for a fluid replay, forces for a granular one) on the service and with
//! the wake-up the solver under test expects. The second link also subscribes to what that role
//! reads (commands, and the tested solver's output); it is drained and discarded, so that no
//! publisher ever waits on a full buffer. The other solver's porosity (read by the coupler
//! only) and statuses are not sent. Commands are sent as recorded except `coupler_pid`, which
//! is this process's: the solver watches it.
//!
//! # Causality
//!
//! Messages are sent in the log's order, but none before the tested solver's messages it
//! depends on have arrived:
//!
//! - a **command** waits for every message of the tested solver recorded before it. The coupler
//!   records a command when it sends it, after draining what it had received, so everything
//!   recorded before a command really was sent before it;
//! - a **message of the other solver** waits for the tested solver's message it answers, found
//!   by step and phase, not by position (the coupler records what it drains in one pass in the
//!   order status, particles, forces, porosity, which need not be the order of sending):
//!   `particles(s, phase)` of the granular side answers the fluid's `forces(s − 1, phase)`;
//!   the fluid's final `forces(n)` answers the granular `particles(n + 1, PREDICTED)` when the
//!   log has one (predictor–corrector); predicted forces answer only the STEP before them.
//!
//! At the end it waits for the rest of the tested solver's recorded messages (its DONE after
//! FINISH), lets it exit (30 s, then it is killed), reaps it and removes stale iceoryx2 nodes.
//! While waiting it watches the solver as [`crate::drive`] does: an exit, a vanished pid, or
//! after START more than [`crate::process::SILENCE`] without a message or heartbeat, is an
//! error within about a second; before READY the scene's `startup_timeout` applies. A solver
//! that stays alive but publishes none of the awaited messages for 10 × the longest pause of
//! the recorded run (at least 30 s) is reported as stalled.
//!
//! # Comparison (`--check`)
//!
//! Each message the tested solver publishes is compared with the next recorded message of its
//! topic from that solver: for particles, forces and porosity the whole payload, header and
//! elements, byte for byte. Their headers hold only deterministic values (step, time, phase,
//! counts, kinetic energy, sub-step and Newton iteration counts, residual, solid volume,
//! minimum porosity; no wall time), so nothing is excluded. Of a status only `protocol_version`,
//! `role`, `kind`, `step`, `disk_count` and `node_count` are compared: `pid` and the text
//! `message` differ by nature. The first difference stops the replay (ABORT) and is named: the
//! message's step (its header's), topic, phase, the header field or the element index and field
//! (from the layout in the log's channel schema), and the recorded and replayed values, with
//! their bits for an `f64`. A message beyond the recorded ones, or a FAILED status where the log
//! has none, is an error too, except after the ABORT of a failed run's log: the recorded solver
//! may have been killed before it published them, and they are ignored.
//!
//! # A truncated log
//!
//! A log without its footer (the recording coupler was killed, [`Log::truncated`]) holds its
//! complete steps only and no end. `--check` refuses it: the recorded run's end cannot be
//! compared. Without `--check` the complete steps are replayed, then a FINISH is sent (the
//! solver's DONE is awaited, not compared) and the report says so.

use crate::drive::{run_id, write_inputs, CoupleError};
use crate::process::{first_gone, Solver, ABORT_GRACE, FINISH_GRACE, WATCH};
use crate::scene::{CoupledScene, CoupledSceneError};
use schemas::diff::{first_difference, slice_payload, status_difference, TopicLayout};
use schemas::participant::Slot;
use schemas::protocol::*;
use schemas::record::{Log, Logged, Message, RecordError, Topic};
use schemas::transport::{remove_stale_nodes, Link, TransportError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Least time a live solver may spend without publishing an awaited message.
const MIN_STALL: Duration = Duration::from_secs(30);

#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// The log (`<out>/exchange.mcap` of a run).
    pub log: PathBuf,
    /// [`Role::Granular`] or [`Role::Fluid`].
    pub solver: Role,
    /// Compare every message the solver publishes with the recorded one.
    pub check: bool,
    /// Folder of the solver's inputs and outputs; `None`: `out/replay-<scene name>`.
    pub out: Option<PathBuf>,
}

/// What a replay did.
#[derive(Clone, Debug)]
pub struct ReplayReport {
    pub log: PathBuf,
    /// The recorded run's id, and the replay's.
    pub recorded_run: String,
    pub run: String,
    pub name: String,
    pub solver: Role,
    pub out: PathBuf,
    /// STEP commands sent.
    pub steps: u64,
    /// Messages sent to the solver: commands and the other solver's messages.
    pub sent: usize,
    /// Messages the solver published, per topic.
    pub published: BTreeMap<Topic, usize>,
    /// With `--check`: messages compared equal with the log (all of `published`).
    pub matched: Option<usize>,
    /// The log had no footer: only its complete steps were replayed, then a FINISH was sent.
    pub truncated: bool,
    /// The recorded run ended with ABORT (it failed): it was replayed up to that ABORT.
    pub aborted: bool,
    /// How the solver's process ended.
    pub exit: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Couple(#[from] CoupleError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Scene(#[from] CoupledSceneError),
    #[error("{}: truncated log (no footer: the recording coupler was killed), it holds only its complete steps and not the run's end; --check needs a complete log (without --check the complete steps are replayed)", file.display())]
    Truncated { file: PathBuf },
    #[error("{}: {detail}", file.display())]
    Unusable { file: PathBuf, detail: String },
    #[error("{}: {mismatch}", file.display())]
    Mismatch { file: PathBuf, mismatch: Box<Mismatch> },
    #[error("{}: the {role} solver published {topic} message #{index} (step {step}), but the log records only {recorded}", file.display())]
    Unexpected { file: PathBuf, role: &'static str, topic: Topic, index: usize, step: u64, recorded: usize },
    #[error("the {role} solver (pid {pid}) runs but published none of the awaited messages for {seconds:.1} s at step {step} (limit: 10 × the longest pause of the recorded run, at least 30 s)")]
    Stalled { role: &'static str, pid: u32, seconds: f64, step: u64 },
}

impl ReplayError {
    /// The replayed solver published something other than the log records.
    pub fn is_mismatch(&self) -> bool {
        matches!(self, ReplayError::Mismatch { .. })
    }
}

/// The first difference between a recorded message and the replayed one.
#[derive(Clone, Debug, PartialEq)]
pub struct Mismatch {
    /// The recorded message's step (its header's, a status's or a command's).
    pub step: u64,
    pub topic: Topic,
    /// The message's index among the solver's recorded messages of its topic (from 0).
    pub index: usize,
    /// PHASE_* of particles and forces.
    pub phase: Option<u32>,
    /// The element (disk or node) index; `None` for a header field or a status.
    pub element: Option<usize>,
    /// The field, with its component for an array (`position[1]`).
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "first difference at step {}, topic {}", self.step, self.topic)?;
        match self.phase {
            Some(PHASE_PREDICTED) => write!(f, " (predicted)")?,
            Some(PHASE_FINAL) => write!(f, " (final)")?,
            _ => {}
        }
        write!(f, ", its message #{} from the solver: ", self.index)?;
        match self.element {
            Some(i) => write!(f, "element {i}, field {}", self.field)?,
            None if self.topic == Topic::Status => write!(f, "field {}", self.field)?,
            None => write!(f, "header, field {}", self.field)?,
        }
        write!(f, ": recorded {}, replayed {}", self.recorded, self.replayed)
    }
}

/// A message to send to the solver under test.
enum Outgoing {
    Command(Command),
    Particles(ParticlesHeader, Vec<DiskState>),
    Forces(ForcesHeader, Vec<DiskForce>),
}

/// A message to send once the solver has published `after` messages of each topic.
struct Action {
    send: Outgoing,
    after: Vec<(Topic, usize)>,
}

/// A recorded message of the solver under test.
struct Expected {
    step: u64,
    phase: Option<u32>,
    payload: Vec<u8>,
    status: Option<Status>,
    /// Compared under `--check` (not a DONE awaited after the FINISH sent to a truncated log).
    compare: bool,
}

/// The log turned into what to send and what to expect.
struct Plan {
    actions: Vec<Action>,
    expected: BTreeMap<Topic, Vec<Expected>>,
    /// Longest pause between two consecutive records after START.
    longest_pause: Duration,
}

/// The topic the tested solver reads from the other solver.
/// Writes the input files stored in the log (a packing, a mesh) under `out/inputs/` and returns
/// the scene text pointing at them, so that the log alone reruns the scene. A log without them
/// keeps the recorded paths.
fn restore_inputs(file: &Path, scene_toml: &str, attachments: &[(String, Vec<u8>)], out: &Path) -> Result<String, ReplayError> {
    let dir = out.join("inputs");
    let mut files = Vec::new();
    for (key, data) in attachments {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| CoupleError::Io { path, source }
        };
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let path = std::path::absolute(dir.join(key)).map_err(io(&dir))?;
        schemas::files::write_atomic(&path, data).map_err(io(&path))?;
        files.push((key.clone(), path));
    }
    CoupledScene::with_input_files(scene_toml, &files).ok_or_else(|| ReplayError::Unusable { file: file.to_path_buf(), detail: "its attachments name input files its scene does not have".into() })
}

/// A log recorded before the column preparation had its own step (`column.preparation.dt`)
/// prepared its column with the coupled step: its scene gets that step back, so that it replays
/// as it ran. A scene that has the key, or no column, is left as it is.
fn with_preparation_step(scene_toml: &str) -> String {
    let Ok(mut scene) = scene_toml.parse::<toml::Table>() else { return scene_toml.to_string() };
    let dt = scene.get("coupling").and_then(|c| c.get("dt")).cloned().unwrap_or(toml::Value::Float(1e-3));
    let Some(column) = scene.get_mut("grains").and_then(|g| g.get_mut("column")).and_then(toml::Value::as_table_mut) else { return scene_toml.to_string() };
    let preparation = column.entry("preparation").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    match preparation.as_table_mut() {
        Some(p) if !p.contains_key("dt") => {
            p.insert("dt".into(), dt);
            scene.to_string()
        }
        _ => scene_toml.to_string(),
    }
}

fn fed_topic(solver: Role) -> Topic {
    match solver {
        Role::Fluid => Topic::Particles,
        _ => Topic::Forces,
    }
}

/// The data topics the tested solver publishes.
fn published_topics(solver: Role) -> &'static [Topic] {
    match solver {
        Role::Fluid => &[Topic::Forces, Topic::Porosity],
        _ => &[Topic::Particles],
    }
}

fn other_role(solver: Role) -> Role {
    match solver {
        Role::Fluid => Role::Granular,
        _ => Role::Fluid,
    }
}

fn header_of(message: &Message) -> (u64, Option<u32>) {
    match message {
        Message::Command(c) => (c.step, None),
        Message::Status(s) => (s.step, None),
        Message::Particles(h, _) => (h.step, Some(h.phase)),
        Message::Forces(h, _) => (h.step, Some(h.phase)),
        Message::Porosity(h, _) => (h.step, None),
    }
}

impl Plan {
    fn build(file: &std::path::Path, messages: Vec<Logged>, solver: Role, truncated: bool) -> Result<Self, ReplayError> {
        let unusable = |detail: String| ReplayError::Unusable { file: file.to_owned(), detail };
        let mut expected: BTreeMap<Topic, Vec<Expected>> = BTreeMap::new();
        // What to send, in log order, with the solver's per-topic counts recorded before it.
        let mut sends: Vec<(Outgoing, BTreeMap<Topic, usize>)> = Vec::new();
        let mut longest_pause = Duration::ZERO;
        let (mut started, mut last_time) = (false, 0u64);
        for logged in messages {
            if started {
                longest_pause = longest_pause.max(Duration::from_nanos(logged.log_time.saturating_sub(last_time)));
            }
            last_time = logged.log_time;
            let (step, phase) = header_of(&logged.message);
            match logged.message {
                Message::Command(c) => {
                    started |= c.kind == COMMAND_START;
                    let counts = expected.iter().map(|(t, v)| (*t, v.len())).collect();
                    sends.push((Outgoing::Command(c), counts));
                }
                Message::Status(s) if s.role == solver as u32 => {
                    expected.entry(Topic::Status).or_default().push(Expected { step, phase, payload: logged.payload, status: Some(s), compare: true });
                }
                Message::Particles(h, disks) if fed_topic(solver) == Topic::Particles => sends.push((Outgoing::Particles(h, disks), BTreeMap::new())),
                Message::Forces(h, forces) if fed_topic(solver) == Topic::Forces => sends.push((Outgoing::Forces(h, forces), BTreeMap::new())),
                _ if published_topics(solver).contains(&logged.topic) => {
                    expected.entry(logged.topic).or_default().push(Expected { step, phase, payload: logged.payload, status: None, compare: true });
                }
                // The other solver's statuses and porosity: nothing the tested solver reads.
                _ => {}
            }
        }
        let commands: Vec<Command> = sends.iter().filter_map(|(s, _)| if let Outgoing::Command(c) = s { Some(*c) } else { None }).collect();
        let Some(first) = commands.first() else { return Err(unusable("the log holds no command: the run never started".into())) };
        if first.kind != COMMAND_START {
            return Err(unusable(format!("the log's first command is of kind {}, not START", first.kind)));
        }
        if !expected.get(&Topic::Status).is_some_and(|s| s.first().and_then(|e| e.status).is_some_and(|s| s.kind == STATUS_READY)) {
            return Err(unusable(format!("the log holds no READY status of the {} solver", solver.name())));
        }
        // A message of the other solver answers the tested solver's message that its phase takes
        // ([`Slot::answers`]), found in the tested solver's stream by step and phase.
        let find = |slot: Slot| {
            let (topic, step, phase) = match slot {
                Slot::Particles { step, phase } => (Topic::Particles, step, Some(phase)),
                Slot::Forces { step, phase } => (Topic::Forces, step, Some(phase)),
                Slot::Porosity { step } => (Topic::Porosity, step, None),
            };
            expected.get(&topic).and_then(|v| v.iter().position(|e| e.step == step && e.phase == phase)).map(|k| (topic, k + 1))
        };
        let flags = commands.first().map_or(0, |c| c.flags);
        let mut actions: Vec<Action> = sends
            .into_iter()
            .map(|(send, counts)| {
                let answered = match &send {
                    Outgoing::Command(_) => None,
                    Outgoing::Particles(h, _) => Slot::Particles { step: h.step, phase: h.phase }.answers(flags),
                    Outgoing::Forces(h, _) => Slot::Forces { step: h.step, phase: h.phase }.answers(flags),
                };
                let after = match &send {
                    Outgoing::Command(_) => counts.into_iter().collect(),
                    _ => answered.and_then(find).into_iter().collect(),
                };
                Action { send, after }
            })
            .collect();
        let last = *commands.last().expect("a first command");
        if truncated && !matches!(last.kind, COMMAND_FINISH | COMMAND_ABORT) {
            // The complete steps, then the end the log lacks: FINISH, and the solver's DONE.
            let steps = commands.iter().filter(|c| c.kind == COMMAND_STEP).count() as u64;
            let finish = Command { kind: COMMAND_FINISH, step: steps, time: 0.0, flags: last.flags & !FLAG_OUTPUT, ..last };
            let after = expected.iter().map(|(t, v)| (*t, v.len())).collect();
            actions.push(Action { send: Outgoing::Command(finish), after });
            let done = Status::new(solver, STATUS_DONE, steps, "");
            expected.entry(Topic::Status).or_default().push(Expected { step: steps, phase: None, payload: Vec::new(), status: Some(done), compare: false });
        }
        Ok(Self { actions, expected, longest_pause })
    }
}

/// Runs the replay (see the module's documentation).
pub fn replay(options: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    let file = &options.log;
    let solver = options.solver;
    let unusable = |detail: String| ReplayError::Unusable { file: file.clone(), detail };
    if !matches!(solver, Role::Granular | Role::Fluid) {
        return Err(unusable("only the granular or the fluid solver can be replayed".into()));
    }
    let log = Log::open(file)?;
    if log.truncated() && options.check {
        return Err(ReplayError::Truncated { file: file.clone() });
    }
    let metadata = log.metadata().clone();
    let out = options.out.clone().unwrap_or_else(|| PathBuf::from("out").join(format!("replay-{}", metadata.extra.get("name").map_or("run", String::as_str))));
    let scene_toml = restore_inputs(file, &with_preparation_step(&metadata.scene_toml), log.attachments(), &out)?;
    let scene = CoupledScene::from_text(&scene_toml, &format!("{} (its `scene` metadata)", file.display()))?;
    if solver == Role::Fluid && !scene.is_immersed() {
        return Err(unusable(format!("scene `{}` is dry (no [flow]): the run had no fluid solver to replay", scene.name)));
    }
    let messages = log.messages().collect::<Result<Vec<_>, _>>()?;
    let plan = Plan::build(file, messages, solver, log.truncated())?;
    let layouts: BTreeMap<Topic, TopicLayout> = Topic::ALL.into_iter().filter_map(|t| TopicLayout::of(&log, t).map(|l| (t, l))).collect();
    drop(log);

    let run = run_id();
    let commands = write_inputs(&scene, &out, &run)?;
    let Some((_, program, args)) = commands.into_iter().find(|(r, _, _)| *r == solver) else {
        return Err(unusable(format!("scene `{}` launches no {} solver", scene.name, solver.name())));
    };
    remove_stale_nodes();
    let link = Link::open(&run, Role::Coupler)?;
    let other = if scene.is_immersed() { Some(Link::open(&run, other_role(solver))?) } else { None };
    let launched = Solver::launch(solver, &program, &args, None).map_err(|source| CoupleError::Launch { role: solver.name(), program: program.clone(), source })?;
    let stall = MIN_STALL.max(plan.longest_pause * 10);
    let mut replayer = Replayer {
        file: file.clone(),
        role: solver,
        check: options.check,
        link,
        other,
        solver: launched,
        startup: Duration::from_secs_f64(scene.coupling.startup_timeout),
        launched_at: Instant::now(),
        stall,
        plan: &plan,
        layouts: &layouts,
        received: BTreeMap::new(),
        matched: 0,
        sent: 0,
        steps: 0,
        handshake_done: false,
        last_command: None,
        last_progress: Instant::now(),
    };
    let result = replayer.run();
    let exit = match &result {
        Ok(()) => replayer.solver.stop(FINISH_GRACE),
        Err(_) => {
            replayer.abort();
            None
        }
    };
    let report = ReplayReport {
        log: file.clone(),
        recorded_run: metadata.run.clone(),
        run,
        name: scene.name.clone(),
        solver,
        out,
        steps: replayer.steps,
        sent: replayer.sent,
        published: replayer.received.clone(),
        matched: options.check.then_some(replayer.matched),
        truncated: plan.expected.values().flatten().any(|e| !e.compare),
        aborted: replayer.last_command.is_some_and(|c| c.kind == COMMAND_ABORT),
        exit,
    };
    drop(replayer);
    crate::drive::release_shared_memory(&report.run);
    result.map(|()| report)
}

struct Replayer<'a> {
    file: PathBuf,
    role: Role,
    check: bool,
    link: Link,
    /// The other solver's ports, to publish its recorded messages (immersed runs).
    other: Option<Link>,
    solver: Solver,
    startup: Duration,
    launched_at: Instant,
    stall: Duration,
    plan: &'a Plan,
    layouts: &'a BTreeMap<Topic, TopicLayout>,
    /// The solver's messages received, per topic.
    received: BTreeMap<Topic, usize>,
    matched: usize,
    sent: usize,
    steps: u64,
    handshake_done: bool,
    last_command: Option<Command>,
    /// Last message from the solver or to it.
    last_progress: Instant,
}

impl Replayer<'_> {
    fn run(&mut self) -> Result<(), ReplayError> {
        let plan = self.plan;
        for action in &plan.actions {
            self.wait_for(&action.after)?;
            self.send(&action.send)?;
        }
        let all: Vec<(Topic, usize)> = plan.expected.iter().map(|(t, v)| (*t, v.len())).collect();
        self.wait_for(&all)
    }

    /// The step for messages: that of the last command sent.
    fn step(&self) -> u64 {
        self.last_command.map_or(0, |c| c.step)
    }

    fn send(&mut self, outgoing: &Outgoing) -> Result<(), ReplayError> {
        self.pump()?;
        match outgoing {
            Outgoing::Command(c) => {
                let command = Command { coupler_pid: std::process::id(), ..*c };
                self.link.send_command(command)?;
                self.handshake_done |= command.kind == COMMAND_START;
                self.steps += u64::from(command.kind == COMMAND_STEP);
                self.last_command = Some(command);
            }
            Outgoing::Particles(h, disks) => self.other_link()?.send_particles(*h, disks)?,
            Outgoing::Forces(h, forces) => self.other_link()?.send_forces(*h, forces)?,
        }
        self.sent += 1;
        self.last_progress = Instant::now();
        Ok(())
    }

    fn other_link(&mut self) -> Result<&mut Link, ReplayError> {
        let file = self.file.clone();
        self.other.as_mut().ok_or(ReplayError::Unusable { file, detail: "the log of a dry scene holds messages of a fluid solver".into() })
    }

    fn satisfied(&self, need: &[(Topic, usize)]) -> bool {
        need.iter().all(|(t, n)| self.received.get(t).copied().unwrap_or(0) >= *n)
    }

    /// Waits until the solver has published `need` messages of each topic, comparing each as it
    /// arrives and watching the process.
    fn wait_for(&mut self, need: &[(Topic, usize)]) -> Result<(), ReplayError> {
        loop {
            self.pump()?;
            if self.satisfied(need) {
                return Ok(());
            }
            let step = self.step();
            let solvers = std::slice::from_mut(&mut self.solver);
            crate::process::sleep(&self.link, solvers, WATCH).map_err(|_| CoupleError::Interrupted { step })?;
            if let Some((_, why)) = first_gone(solvers, self.handshake_done) {
                // What it sent before it went still counts.
                self.pump()?;
                if self.satisfied(need) {
                    return Ok(());
                }
                return Err(CoupleError::gone(&self.solver, why, self.handshake_done, step).into());
            }
            if !self.handshake_done && self.launched_at.elapsed() > self.startup {
                return Err(CoupleError::Startup { role: self.role.name(), timeout: self.startup }.into());
            }
            if self.handshake_done && self.last_progress.elapsed() > self.stall {
                let pid = self.solver.pid.unwrap_or(0);
                return Err(ReplayError::Stalled { role: self.role.name(), pid, seconds: self.last_progress.elapsed().as_secs_f64(), step: self.step() });
            }
        }
    }

    /// Takes everything that has arrived: the solver's messages are checked against the log (in
    /// the order it sends them: a fluid sends porosity before forces), the rest is discarded
    /// (this process's own messages of the other solver, and what the other solver's ports read).
    fn pump(&mut self) -> Result<(), ReplayError> {
        while let Some(s) = self.link.receive_status()? {
            if s.role == self.role as u32 {
                self.arrived(Topic::Status, bytes_of(std::slice::from_ref(&s)).to_vec(), Some(s))?;
            }
        }
        while let Some(p) = self.link.receive_porosity()? {
            if self.role == Role::Fluid {
                self.arrived(Topic::Porosity, slice_payload(&p.header, &p.items), None)?;
            }
        }
        while let Some(f) = self.link.receive_forces()? {
            if self.role == Role::Fluid {
                self.arrived(Topic::Forces, slice_payload(&f.header, &f.items), None)?;
            }
        }
        while let Some(p) = self.link.receive_particles()? {
            if self.role == Role::Granular {
                self.arrived(Topic::Particles, slice_payload(&p.header, &p.items), None)?;
            }
        }
        if let Some(other) = &self.other {
            while other.receive_command()?.is_some() {}
            while other.receive_particles()?.is_some() {}
            while other.receive_forces()?.is_some() {}
        }
        Ok(())
    }

    /// One message of the solver: the next of its topic in the log.
    fn arrived(&mut self, topic: Topic, payload: Vec<u8>, status: Option<Status>) -> Result<(), ReplayError> {
        self.solver.last_heard = Instant::now();
        self.last_progress = Instant::now();
        let index = self.received.get(&topic).copied().unwrap_or(0);
        let recorded = self.plan.expected.get(&topic).map_or(0, Vec::len);
        let Some(expected) = self.plan.expected.get(&topic).and_then(|v| v.get(index)) else {
            if self.last_command.is_some_and(|c| c.kind == COMMAND_ABORT) {
                // After the log's ABORT: the recorded solver may have been killed before it
                // published this, or its FAILED may not have been recorded.
                return Ok(());
            }
            let step = status.map_or_else(|| payload.get(..8).map_or(0, |b| u64::from_ne_bytes(b.try_into().unwrap_or_default())), |s| s.step);
            return Err(ReplayError::Unexpected { file: self.file.clone(), role: self.role.name(), topic, index, step, recorded });
        };
        *self.received.entry(topic).or_default() += 1;
        if let Some(s) = status {
            let recorded_kind = expected.status.map_or(0, |e| e.kind);
            if s.kind == STATUS_FAILED && recorded_kind != STATUS_FAILED {
                return Err(CoupleError::Failed { role: self.role.name(), step: s.step, message: s.text() }.into());
            }
            self.solver.finished |= matches!(s.kind, STATUS_DONE | STATUS_FAILED);
        }
        if !(self.check && expected.compare) {
            return Ok(());
        }
        let difference = match (status, expected.status) {
            (Some(got), Some(want)) => status_difference(&want, &got),
            _ => first_difference(self.layouts.get(&topic), &expected.payload, &payload),
        };
        match difference {
            None => {
                self.matched += 1;
                Ok(())
            }
            Some(d) => {
                let mismatch = Mismatch { step: expected.step, topic, index, phase: expected.phase, element: d.element, field: d.field, recorded: d.recorded, replayed: d.replayed };
                Err(ReplayError::Mismatch { file: self.file.clone(), mismatch: Box::new(mismatch) })
            }
        }
    }

    /// ABORT (the step of the last command), then the solver is stopped after a short grace.
    fn abort(&mut self) {
        let base = self.last_command.unwrap_or(Command { protocol_version: PROTOCOL_VERSION, ..Default::default() });
        let abort = Command { kind: COMMAND_ABORT, time: 0.0, flags: base.flags & !FLAG_OUTPUT, coupler_pid: std::process::id(), ..base };
        let _ = self.link.send_command(abort);
        self.solver.stop(ABORT_GRACE);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_before_the_preparation_step_prepares_with_the_coupled_step() {
        let old = "[coupling]\ndt = 0.002\n\n[grains.column]\nwidth = 0.1\n\n[grains.column.preparation]\nfill_fraction = 0.75\n";
        let scene: toml::Table = with_preparation_step(old).parse().unwrap();
        assert_eq!(scene["grains"]["column"]["preparation"]["dt"].as_float(), Some(0.002));
        let new = "[coupling]\ndt = 0.002\n\n[grains.column.preparation]\ndt = 0.001\n";
        assert_eq!(with_preparation_step(new), new);
        let packed = "[coupling]\ndt = 0.002\n\n[grains.packing]\nfile = \"p.json\"\n";
        assert_eq!(with_preparation_step(packed), packed);
    }
}
