//! The coupler's side of a run (docs/protocol.md): launch the solvers, handshake, drive the
//! lock-step loop until the grains rest or time runs out, record every message to MCAP, and
//! shut down — on success with FINISH, on any failure with ABORT — leaving every file valid.

use crate::placement::{Cores, Pinned, Placement};
use crate::process::{bin_dir, first_gone, when_gone, Gone, Solver, ABORT_GRACE, FINISH_GRACE, WATCH};
use crate::scene::CoupledScene;
use schemas::anticipate::{Plan, Waits};
use schemas::participant::{Phase, Slot};
use schemas::protocol::*;
use schemas::record::{RecordError, Recorder, RunMetadata};
use schemas::transport::{remove_stale_nodes, remove_stale_nodes_of_run, Link, TransportError};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};


#[derive(Clone, Debug)]
pub struct DriveOptions {
    pub out: PathBuf,
    pub quiet: bool,
    /// Wait for solvers started by hand instead of launching them.
    pub by_hand: bool,
    /// Where the launched solvers run (solvers started by hand stay where they were started).
    pub placement: Placement,
}

#[derive(Debug, thiserror::Error)]
pub enum CoupleError {
    #[error("{path}: {source}", path = .path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("cannot launch the {role} solver `{program}`: {source} (build the solvers with `cargo build --release --workspace`, or set GRAINFLOW_BIN_DIR)", program = .program.display())]
    Launch { role: &'static str, program: PathBuf, source: std::io::Error },
    #[error("the {role} solver (pid {pid}) {why} {when}")]
    Gone { role: &'static str, pid: String, why: Gone, when: String },
    #[error("the {role} solver failed at step {step}: {message}")]
    Failed { role: &'static str, step: u64, message: String },
    #[error("the {role} solver broke the protocol at step {step}: {message}")]
    Protocol { role: &'static str, step: u64, message: String },
    #[error("the {role} solver was not ready within {timeout:?} of its launch")]
    Startup { role: &'static str, timeout: Duration },
    #[error("the {role} solver did not report DONE within {timeout:?} of FINISH")]
    Finish { role: &'static str, timeout: Duration },
    #[error("interrupted by a signal at step {step}")]
    Interrupted { step: u64 },
}

impl CoupleError {
    pub(crate) fn gone(solver: &Solver, why: Gone, handshake_done: bool, step: u64) -> Self {
        let when = when_gone(&why, handshake_done, step);
        CoupleError::Gone { role: solver.role.name(), pid: solver.pid.map_or("?".into(), |p| p.to_string()), why, when }
    }
}

/// What the coupler saw of a run.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    pub run: String,
    /// `rest` or `max_time`.
    pub status: String,
    pub steps: u64,
    pub time: f64,
    pub wall_seconds: f64,
    /// Wall seconds summed over the steps, from the coupler's receipt times of the step's
    /// messages: the fluid from STEP to the forces f₀ and, with the predictor–corrector, from
    /// the predicted particles to the final forces; the grains the rest, up to their final
    /// particles (the prediction included, as in [`crate::inprocess::Stages`]).
    pub fluid_seconds: f64,
    pub grain_seconds: f64,
    pub substeps: u64,
    pub unconverged_substeps: u64,
    /// Wall seconds from the receipt of each step's final particles to the next STEP's
    /// publication (the coupler's share of the critical path).
    pub turnaround_seconds: f64,
    /// The CPUs of the launched solvers and of the coupler (`None`: placed by the kernel).
    pub placement: Option<Cores>,
}

/// A message of a solver that the loop waits for.
enum Incoming {
    Status(Status),
    Particles(ParticlesHeader),
    Forces(ForcesHeader),
}


struct Driver<'a> {
    scene: &'a CoupledScene,
    link: Link,
    recorder: Option<Recorder>,
    solvers: Vec<Solver>,
    queue: Vec<Incoming>,
    step: u64,
    disk_count: u32,
    node_count: u32,
    handshake_done: bool,
    /// When the current step's forces f₀ (PREDICTED) and predicted particles arrived.
    predicted_at: [Option<Instant>; 2],
    /// The step's two waits: 0 the final forces, 1 the final particles.
    waits: Waits,
    /// Where the launched solvers and the coupler run, and the coupler's pinning, undone on drop.
    placement: Option<Cores>,
    pinned: Option<Pinned>,
}

/// A unique run id: the services of two runs never collide.
pub fn run_id() -> String {
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    format!("{}-{:x}", std::process::id(), nanos & 0xffff_ffff_ffff)
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// Runs `scene` as run `run` ([`run_id`]) into `options.out` (scene files for the solvers,
/// `exchange.mcap`, the VTK series written by the solvers). On failure every solver still there
/// is aborted and stopped, and everything written so far stays valid.
pub fn drive(scene: &CoupledScene, options: &DriveOptions, run: &str) -> Result<Outcome, CoupleError> {
    let out = &options.out;
    let commands = write_inputs(scene, out, run)?;
    remove_stale_nodes();
    let link = Link::open(run, Role::Coupler)?;
    let mut metadata = RunMetadata::new(scene.resolved_toml(), run);
    metadata.extra.insert("name".into(), scene.name.clone());
    let mut recorder = Recorder::create(&out.join("exchange.mcap"), &metadata)?;
    for (key, path) in scene.input_files() {
        let data = std::fs::read(&path).map_err(|source| CoupleError::Io { path: path.clone(), source })?;
        recorder.attach(key, &data)?;
    }
    let mut driver = Driver { scene, link, recorder: Some(recorder), solvers: Vec::new(), queue: Vec::new(), step: 0, disk_count: 0, node_count: 0, handshake_done: false, predicted_at: [None; 2], waits: Waits::default(), placement: None, pinned: None };
    let started = Instant::now();
    let result = driver.launch(commands, options.by_hand, options.placement).and_then(|()| driver.lead(options.quiet)).and_then(|outcome| driver.finish().map(|()| outcome));
    let result = match result {
        Ok(mut outcome) => {
            outcome.run = run.to_string();
            outcome.placement = driver.placement.clone();
            outcome.wall_seconds = started.elapsed().as_secs_f64();
            Ok(outcome)
        }
        Err(e) => {
            driver.abort();
            Err(e)
        }
    };
    if let Some(recorder) = driver.recorder.take() {
        recorder.finish()?;
    }
    drop(driver);
    release_shared_memory(run);
    result
}

/// Removes what dead processes left in shared memory, waiting (up to a second) for the dead
/// nodes of `run` that another process's cleanup is removing; warns about any still there.
pub(crate) fn release_shared_memory(run: &str) {
    let left = remove_stale_nodes_of_run(run, Duration::from_secs(1));
    if !left.is_empty() {
        eprintln!("warning: iceoryx2 nodes of run {run} are still in shared memory: {}", left.join(", "));
    }
}

/// The solvers' command lines, after writing their scene files under `out`.
pub(crate) fn write_inputs(scene: &CoupledScene, out: &Path, run: &str) -> Result<Vec<(Role, PathBuf, Vec<String>)>, CoupleError> {
    let write = |path: PathBuf, text: &str| -> Result<PathBuf, CoupleError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| CoupleError::Io { path: dir.to_path_buf(), source })?;
        }
        schemas::files::write_atomic(&path, text.as_bytes()).map_err(|source| CoupleError::Io { path: path.clone(), source })?;
        Ok(std::path::absolute(&path).unwrap_or(path))
    };
    let abs = |p: &Path| std::path::absolute(p).unwrap_or(p.to_path_buf()).display().to_string();
    write(out.join("scene.toml"), &scene.resolved_toml())?;
    let c = &scene.coupling;
    let timeout = c.startup_timeout.to_string();
    let granular_scene = write(out.join("granular").join("scene.toml"), &scene.granular_scene_toml())?;
    let mut commands = vec![(
        Role::Granular,
        bin_dir().join("granular"),
        ["couple", "--run", run, "--scene", &granular_scene.display().to_string(), "--out", &abs(&out.join("granular")), "--vtk-root", &abs(out), "--volume-scale", &c.volume_scale.to_string(), "--startup-timeout", &timeout]
            .map(String::from)
            .to_vec(),
    )];
    if let Some(text) = scene.fluid_scene_toml() {
        let fluid_scene = write(out.join("fluid").join("scene.toml"), &text)?;
        let settings = toml::to_string(&c.settings).expect("coupling settings serialise");
        let coupling = write(out.join("fluid").join("coupling.toml"), &settings)?;
        let args = ["couple", "--run", run, "--scene", &fluid_scene.display().to_string(), "--coupling", &coupling.display().to_string(), "--out", &abs(&out.join("fluid")), "--vtk-root", &abs(out), "--startup-timeout", &timeout];
        let (program, mut all) = match &c.fluid_command {
            Some(command) => (PathBuf::from(&command[0]), command[1..].to_vec()),
            None => (bin_dir().join("fluid"), Vec::new()),
        };
        all.extend(args.map(String::from));
        commands.push((Role::Fluid, program, all));
    }
    Ok(commands)
}

impl Driver<'_> {
    /// Launches the solvers (or prints their command lines for a launch by hand) and performs
    /// the handshake: READY from each (protocol version, counts), then START.
    fn launch(&mut self, commands: Vec<(Role, PathBuf, Vec<String>)>, by_hand: bool, placement: Placement) -> Result<(), CoupleError> {
        let cores = if by_hand || placement == Placement::Free { None } else { Cores::shared() };
        for (role, program, args) in commands {
            let solver = if by_hand {
                let line = std::iter::once(program.display().to_string()).chain(args).collect::<Vec<_>>().join(" ");
                eprintln!("waiting for the {} solver; start it with:\n  {line}", role.name());
                Solver::by_hand(role)
            } else {
                Solver::launch(role, &program, &args, cores.as_ref().map(|c| c.solvers)).map_err(|source| CoupleError::Launch { role: role.name(), program: program.clone(), source })?
            };
            self.solvers.push(solver);
        }
        self.pinned = cores.as_ref().and_then(|c| Pinned::to(&c.coupler));
        self.placement = cores.filter(|_| self.pinned.is_some());
        crate::process::yield_cores();
        let timeout = Duration::from_secs_f64(self.scene.coupling.startup_timeout);
        let deadline = Instant::now() + timeout;
        let mut ready = vec![false; self.solvers.len()];
        while ready.contains(&false) {
            if let Some(status) = self.take(|m| matches!(m, Incoming::Status(_)), Some(deadline), None)? {
                let Incoming::Status(s) = status else { unreachable!() };
                self.ready(&s, &mut ready)?;
            } else {
                let late = self.solvers.iter().zip(&ready).find(|(_, r)| !**r).map(|(s, _)| s.role).unwrap_or(Role::Granular);
                return Err(CoupleError::Startup { role: late.name(), timeout });
            }
        }
        self.handshake_done = true;
        let start = self.command(COMMAND_START, 0.0);
        self.send(start)
    }

    /// Checks one READY status and notes the solver's counts and pid.
    fn ready(&mut self, s: &Status, ready: &mut [bool]) -> Result<(), CoupleError> {
        let role = Role::from_u32(s.role).ok_or_else(|| CoupleError::Protocol { role: "unknown", step: 0, message: format!("status from role {}", s.role) })?;
        let k = self.solvers.iter().position(|x| x.role == role).ok_or_else(|| CoupleError::Protocol { role: role.name(), step: 0, message: "this run has no such solver".into() })?;
        let fail = |message: String| CoupleError::Protocol { role: role.name(), step: 0, message };
        if s.protocol_version != PROTOCOL_VERSION {
            return Err(fail(format!("it speaks protocol version {}, the coupler {PROTOCOL_VERSION}", s.protocol_version)));
        }
        if s.kind != STATUS_READY {
            return Err(fail(format!("expected READY (status kind {STATUS_READY}), got kind {}: {}", s.kind, s.text())));
        }
        match role {
            Role::Granular => self.disk_count = s.disk_count,
            _ => self.node_count = s.node_count,
        }
        self.solvers[k].pid.get_or_insert(s.pid);
        ready[k] = true;
        Ok(())
    }

    /// Steps until the grains rest or time runs out.
    fn lead(&mut self, quiet: bool) -> Result<Outcome, CoupleError> {
        let g = &self.scene.grains.scene.time;
        let c = &self.scene.coupling;
        let criterion = self.scene.rest_criterion();
        let bar = crate::progress::bar(quiet, g.max_time);
        let mut state = self.particles(0)?;
        let mut outcome = Outcome::default();
        let busy_before = self.link.publishing().0;
        let mut next_frame = c.output_interval;
        let started = Instant::now();
        let status = loop {
            if let Some(rest) = criterion.stop(state.time, state.kinetic_energy) {
                break if rest { "rest" } else { "max_time" };
            }
            let mut command = self.command(COMMAND_STEP, state.time);
            let end = state.time + c.dt;
            if c.output_interval > 0.0 && end >= next_frame - 1e-12 {
                command.flags |= FLAG_OUTPUT;
                next_frame += c.output_interval;
            }
            let (sent, sent_ns) = (Instant::now(), now_ns());
            // The command goes out first: the previous step's chunk is compressed and written
            // while the solvers work on this step, and this step's chunk starts with the command,
            // logged at the time it was sent.
            self.link.send_command(command)?;
            // Let a solver that polls for this command on our core run before the compression,
            // which would otherwise delay the command's delivery.
            std::thread::yield_now();
            self.record(Recorder::end_step)?;
            self.record(|r| r.record_command(&command, sent_ns))?;
            // Each solver's final message of the step, in the order of its phases; the
            // predictions are timed as they are pumped.
            let mut forces_at = sent;
            for phase in Phase::of_step(command.flags) {
                match phase.outputs(self.step, command.flags).last() {
                    Some(Slot::Forces { phase: PHASE_FINAL, .. }) => {
                        self.final_forces()?;
                        forces_at = Instant::now();
                    }
                    Some(Slot::Particles { step, phase: PHASE_FINAL }) => state = self.particles(step)?,
                    _ => {}
                }
            }
            // Messages drained together share a receipt time, in any order: the prediction
            // starts no earlier than f₀'s receipt.
            let fluid = match std::mem::take(&mut self.predicted_at) {
                [Some(f0), Some(predicted)] => f0.saturating_duration_since(sent) + forces_at.saturating_duration_since(predicted.max(f0)),
                _ => forces_at - sent,
            };
            outcome.fluid_seconds += fluid.as_secs_f64();
            outcome.grain_seconds += sent.elapsed().saturating_sub(fluid).as_secs_f64();
            outcome.substeps += u64::from(state.substeps);
            outcome.unconverged_substeps += u64::from(state.unconverged);
            self.step += 1;
            crate::progress::update(&bar, state.time, self.step, started, state.kinetic_energy);
        };
        bar.finish_and_clear();
        outcome.turnaround_seconds = (self.link.publishing().0 - busy_before).as_secs_f64();
        self.record(Recorder::end_step)?;
        outcome.status = status.into();
        outcome.steps = self.step;
        outcome.time = state.time;
        Ok(outcome)
    }

    fn command(&self, kind: u32, time: f64) -> Command {
        let c = &self.scene.coupling;
        let flags = self.scene.step_flags();
        Command { protocol_version: PROTOCOL_VERSION, kind, step: self.step, time, dt: c.dt, flags, disk_count: self.disk_count, alpha: c.alpha, coupler_pid: std::process::id(), reserved: 0 }
    }

    fn send(&mut self, command: Command) -> Result<(), CoupleError> {
        if let Some(r) = self.recorder.as_mut() {
            r.record_command(&command, now_ns())?;
        }
        Ok(self.link.send_command(command)?)
    }

    /// Waits for the grains' final particles of step `step`.
    fn particles(&mut self, step: u64) -> Result<ParticlesHeader, CoupleError> {
        let found = self.take(|m| matches!(m, Incoming::Particles(h) if h.phase == PHASE_FINAL), None, Some(1))?;
        let Some(Incoming::Particles(h)) = found else { unreachable!("no deadline") };
        if h.step != step {
            return Err(CoupleError::Protocol { role: "granular", step: self.step, message: format!("particles of step {} instead of {step}", h.step) });
        }
        Ok(h)
    }

    /// Waits for the fluid's final forces of the current step.
    fn final_forces(&mut self) -> Result<(), CoupleError> {
        let step = self.step;
        self.take(|m| matches!(m, Incoming::Forces(h) if h.phase == PHASE_FINAL && h.step == step), None, Some(0))?;
        if self.queue.iter().any(|m| matches!(m, Incoming::Forces(_))) {
            return Err(CoupleError::Protocol { role: "fluid", step, message: "more than one final forces message".into() });
        }
        Ok(())
    }

    /// Waits for the first queued message `wanted` accepts (the others stay queued), pumping
    /// and recording everything that arrives and watching the solvers; `None` at `deadline`. A
    /// wait at a `position` of the step polls shortly before it is due ([`schemas::anticipate`]);
    /// the solvers are watched after every sleep.
    fn take(&mut self, wanted: impl Fn(&Incoming) -> bool, deadline: Option<Instant>, position: Option<usize>) -> Result<Option<Incoming>, CoupleError> {
        let origin = self.waits.origin(self.link.published());
        loop {
            self.pump()?;
            if let Some(k) = self.queue.iter().position(&wanted) {
                if let Some(p) = position {
                    self.waits.ended(p, origin);
                }
                self.link.mark_ready();
                return Ok(Some(self.queue.remove(k)));
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Ok(None);
            }
            match position.map_or(Plan::Sleep(WATCH), |p| self.waits.plan(p, origin, WATCH)) {
                Plan::Spin => std::thread::yield_now(),
                Plan::Sleep(timeout) => {
                    crate::process::sleep(&self.link, &mut self.solvers, timeout).map_err(|_| CoupleError::Interrupted { step: self.step })?;
                    self.watch()?;
                }
            }
        }
    }

    fn heard(&mut self, role: Role) {
        if let Some(s) = self.solvers.iter_mut().find(|s| s.role == role) {
            s.last_heard = Instant::now();
        }
    }

    /// A solver that died, vanished or fell silent ends the run.
    fn watch(&mut self) -> Result<(), CoupleError> {
        if first_gone(&mut self.solvers, self.handshake_done).is_none() {
            return Ok(());
        }
        // A solver that just exited may have sent its DONE or FAILED last: that message, not
        // the exit, says how it ended.
        self.pump()?;
        match first_gone(&mut self.solvers, self.handshake_done) {
            Some((k, why)) => Err(CoupleError::gone(&self.solvers[k], why, self.handshake_done, self.step)),
            None => Ok(()),
        }
    }

    /// Records everything that has arrived, checks it, and queues what the loop waits for.
    fn pump(&mut self) -> Result<(), CoupleError> {
        let (t, received) = (now_ns(), Instant::now());
        // A FAILED status is reported only after the messages drained with it have been checked:
        // a solver that fails on its peer's broken message (whose FAILED may be drained first)
        // must not hide the peer's protocol error, the cause.
        let mut failed = None;
        while let Some(s) = self.link.receive_status()? {
            self.record(|r| r.record_status(&s, t))?;
            if let Some(role) = Role::from_u32(s.role) {
                self.heard(role);
                match s.kind {
                    STATUS_FAILED => {
                        failed.get_or_insert(CoupleError::Failed { role: role.name(), step: s.step, message: s.text() });
                    }
                    STATUS_DONE => self.solvers.iter_mut().filter(|x| x.role == role).for_each(|x| x.finished = true),
                    _ => {}
                }
            }
            self.queue.push(Incoming::Status(s));
        }
        while let Some(p) = self.link.receive_particles()? {
            self.check_length("granular", "particles", p.header.count, p.items.len(), self.disk_count)?;
            self.record(|r| r.record_particles(&p.header, &p.items, t))?;
            self.heard(Role::Granular);
            self.check_count("granular", "particles", p.header.count, p.items.len(), self.disk_count)?;
            if p.header.phase == PHASE_FINAL {
                self.queue.push(Incoming::Particles(p.header));
            } else {
                self.predicted_at[1] = Some(received);
            }
        }
        while let Some(f) = self.link.receive_forces()? {
            self.check_length("fluid", "forces", f.header.count, f.items.len(), self.disk_count)?;
            self.record(|r| r.record_forces(&f.header, &f.items, t))?;
            self.heard(Role::Fluid);
            self.check_count("fluid", "forces", f.header.count, f.items.len(), self.disk_count)?;
            if f.header.step != self.step {
                return Err(CoupleError::Protocol { role: "fluid", step: self.step, message: format!("forces of step {}", f.header.step) });
            }
            if let Some(i) = f.items.iter().position(|x| !x.is_finite()) {
                return Err(CoupleError::Protocol { role: "fluid", step: self.step, message: format!("the force on disk {i} is not finite") });
            }
            if f.header.phase == PHASE_FINAL {
                self.queue.push(Incoming::Forces(f.header));
            } else {
                self.predicted_at[0] = Some(received);
            }
        }
        while let Some(p) = self.link.receive_porosity()? {
            self.check_length("fluid", "porosity", p.header.count, p.items.len(), self.node_count)?;
            self.record(|r| r.record_porosity(&p.header, &p.items, t))?;
            self.heard(Role::Fluid);
            self.check_count("fluid", "porosity", p.header.count, p.items.len(), self.node_count)?;
        }
        failed.map_or(Ok(()), Err)
    }

    fn record(&mut self, f: impl FnOnce(&mut Recorder) -> Result<(), RecordError>) -> Result<(), CoupleError> {
        match self.recorder.as_mut() {
            Some(r) => Ok(f(r)?),
            None => Ok(()),
        }
    }

    /// A slice message whose header count is not its length cannot be recorded (a logged payload
    /// is the header and `count` elements): refused before recording, with `check_count`'s error.
    fn check_length(&self, role: &'static str, what: &str, header: u32, items: usize, expected: u32) -> Result<(), CoupleError> {
        if header as usize != items {
            return self.check_count(role, what, header, items, expected);
        }
        Ok(())
    }

    /// A slice message's header count, its length and the run's count must agree.
    fn check_count(&self, role: &'static str, what: &str, header: u32, items: usize, expected: u32) -> Result<(), CoupleError> {
        if header as usize != items || header != expected {
            return Err(CoupleError::Protocol { role, step: self.step, message: format!("{what} with count {header} and {items} elements, expected {expected}") });
        }
        Ok(())
    }

    /// FINISH, then each solver's DONE (they write their last frames and summaries) and exit.
    fn finish(&mut self) -> Result<(), CoupleError> {
        let finish = self.command(COMMAND_FINISH, 0.0);
        self.send(finish)?;
        let deadline = Instant::now() + FINISH_GRACE;
        let mut done = 0;
        while done < self.solvers.len() {
            if self.take(|m| matches!(m, Incoming::Status(s) if s.kind == STATUS_DONE), Some(deadline), None)?.is_none() {
                let late = self.solvers.iter().find(|s| !s.finished).map_or("a", |s| s.role.name());
                return Err(CoupleError::Finish { role: late, timeout: FINISH_GRACE });
            }
            done += 1;
        }
        for s in &mut self.solvers {
            s.stop(FINISH_GRACE);
        }
        Ok(())
    }

    /// ABORT to every solver still there, then stop them (killed after a short grace).
    fn abort(&mut self) {
        let abort = self.command(COMMAND_ABORT, 0.0);
        let _ = self.send(abort);
        for s in &mut self.solvers {
            s.stop(ABORT_GRACE);
        }
    }
}
