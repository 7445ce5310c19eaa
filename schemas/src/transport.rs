//! The protocol's transport over iceoryx2 shared memory (docs/protocol.md): one publish–subscribe
//! service per message kind and one event service per participant to wake it, all named under
//! `grainflow/<run>/`, so that two runs on one machine never share a service.
//!
//! Lock-step and lossless: safe overflow is off, publishers retry until delivered, and buffers
//! hold [`BUFFER`] samples, more than the at most three messages of one kind a step produces
//! before the coupler drains them. Slices grow by powers of two, so a publisher sized for the
//! run's disks or nodes never runs out. A participant sleeps on its event listener: no core is
//! burnt waiting.

use crate::protocol::{Command, DiskForce, DiskState, ForcesHeader, ParticlesHeader, PorosityHeader, Role, Status};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::cell::Cell;
use std::time::{Duration, Instant};

/// Samples a subscriber can hold before the publisher has to wait.
pub const BUFFER: usize = 8;
/// Interval of a solver's heartbeat (docs/protocol.md, "Liveness").
pub const HEARTBEAT: Duration = Duration::from_millis(200);
/// Event id of a heartbeat; a message's wake-up uses the sender's role as its id.
pub const HEARTBEAT_EVENT: usize = 16;

#[derive(Debug, thiserror::Error)]
#[error("iceoryx2: {what}: {detail}")]
pub struct TransportError {
    pub what: String,
    pub detail: String,
}

fn fail<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> TransportError {
    let what = what.into();
    move |e| TransportError { what, detail: format!("{e:?}") }
}

/// The service `grainflow/<run>/<what>`.
pub fn service_name(run: &str, what: &str) -> Result<ServiceName, TransportError> {
    let name = format!("grainflow/{run}/{what}");
    ServiceName::new(&name).map_err(fail(format!("service name `{name}`")))
}

/// The event service that wakes `role`.
fn wake_name(run: &str, role: Role) -> Result<ServiceName, TransportError> {
    service_name(run, &format!("wake/{}", role.name()))
}

type Ipc = ipc::Service;
type Slice<H, T> = PortFactory<Ipc, [T], H>;

/// Opens or creates a publish–subscribe service with the protocol's lossless settings.
macro_rules! pub_sub {
    ($node:expr, $run:expr, $what:literal, $payload:ty, $header:ty) => {
        $node
            .service_builder(&service_name($run, $what)?)
            .publish_subscribe::<$payload>()
            .user_header::<$header>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(BUFFER)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .max_publishers(4)
            .max_subscribers(4)
            .max_nodes(8)
            .open_or_create()
            .map_err(fail(format!("service `{}` of run {}", $what, $run)))?
    };
}

/// The ports of one participant. A port the role does not use is `None`.
pub struct Link {
    pub role: Role,
    pub run: String,
    node: Node<Ipc>,
    wake: iceoryx2::port::listener::Listener<Ipc>,
    notify: Vec<(Role, iceoryx2::port::notifier::Notifier<Ipc>)>,
    /// When this participant last published a message (its readers react from then on).
    published: Cell<Instant>,
    /// When the work toward the next publication began: the end of the last wait
    /// ([`Link::mark_ready`]) or of the last notification.
    ready: Cell<Instant>,
    /// Time from `ready` to each publication (computing and writing messages), and time spent
    /// notifying readers.
    busy: Cell<Duration>,
    notifying: Cell<Duration>,
    particles: Slice<ParticlesHeader, DiskState>,
    forces: Slice<ForcesHeader, DiskForce>,
    porosity: Slice<PorosityHeader, f64>,
    command_tx: Option<iceoryx2::port::publisher::Publisher<Ipc, Command, ()>>,
    command_rx: Option<iceoryx2::port::subscriber::Subscriber<Ipc, Command, ()>>,
    status_tx: Option<iceoryx2::port::publisher::Publisher<Ipc, Status, ()>>,
    status_rx: Option<iceoryx2::port::subscriber::Subscriber<Ipc, Status, ()>>,
    particles_tx: Option<iceoryx2::port::publisher::Publisher<Ipc, [DiskState], ParticlesHeader>>,
    particles_rx: Option<iceoryx2::port::subscriber::Subscriber<Ipc, [DiskState], ParticlesHeader>>,
    forces_tx: Option<iceoryx2::port::publisher::Publisher<Ipc, [DiskForce], ForcesHeader>>,
    forces_rx: Option<iceoryx2::port::subscriber::Subscriber<Ipc, [DiskForce], ForcesHeader>>,
    porosity_tx: Option<iceoryx2::port::publisher::Publisher<Ipc, [f64], PorosityHeader>>,
    porosity_rx: Option<iceoryx2::port::subscriber::Subscriber<Ipc, [f64], PorosityHeader>>,
}

/// What a participant subscribes to: the coupler records everything; a solver reads the
/// commands and the other solver's output.
fn subscribes(role: Role, what: &str) -> bool {
    match role {
        Role::Coupler => what != "command",
        Role::Granular => what == "command" || what == "forces",
        Role::Fluid => what == "command" || what == "particles",
    }
}

/// Who a participant's message of kind `what` must wake.
fn readers(what: &str) -> &'static [Role] {
    match what {
        "command" => &[Role::Granular, Role::Fluid],
        "particles" => &[Role::Fluid, Role::Coupler],
        "forces" => &[Role::Granular, Role::Coupler],
        _ => &[Role::Coupler],
    }
}

/// A received slice message (header and elements), copied out of shared memory.
pub struct Received<H, T> {
    pub header: H,
    pub items: Vec<T>,
}

macro_rules! take_slice {
    ($rx:expr, $what:literal) => {{
        match $rx.as_ref() {
            None => None,
            Some(rx) => match rx.receive().map_err(fail(concat!("receive ", $what)))? {
                None => None,
                Some(sample) => {
                    let header = *sample.user_header();
                    let items = sample.payload().to_vec();
                    Some(Received { header, items })
                }
            },
        }
    }};
}

impl Link {
    /// Opens the run's services and this role's ports. The node is named `<role>-<run>`.
    pub fn open(run: &str, role: Role) -> Result<Self, TransportError> {
        quiet_logs();
        let node_name = NodeName::new(&format!("{}-{run}", role.name())).map_err(fail("node name"))?;
        let node = NodeBuilder::new().name(&node_name).create::<Ipc>().map_err(fail("create node"))?;
        let command = pub_sub!(node, run, "command", Command, ());
        let status = pub_sub!(node, run, "status", Status, ());
        let particles = pub_sub!(node, run, "particles", [DiskState], ParticlesHeader);
        let forces = pub_sub!(node, run, "forces", [DiskForce], ForcesHeader);
        let porosity = pub_sub!(node, run, "porosity", [f64], PorosityHeader);
        let event = |r: Role| {
            node.service_builder(&wake_name(run, r)?)
                .event()
                .max_notifiers(8)
                .max_listeners(2)
                .max_nodes(8)
                .open_or_create()
                .map_err(fail(format!("wake service of {}", r.name())))
        };
        let wake = event(role)?.listener_builder().create().map_err(fail("listener"))?;
        let mut notify = Vec::new();
        // In the order the readers act on a message: the fluid starts a STEP (the granular then
        // waits for its forces), and the coupler only records. Waking a reader may hand it the
        // sender's core, and the later readers' notifications wait for the sender's return.
        for r in [Role::Fluid, Role::Granular, Role::Coupler] {
            if r != role {
                notify.push((r, event(r)?.notifier_builder().create().map_err(fail("notifier"))?));
            }
        }
        let sub = |what: &str| subscribes(role, what);
        let command_rx = if sub("command") { Some(command.subscriber_builder().create().map_err(fail("subscriber command"))?) } else { None };
        let status_rx = if sub("status") { Some(status.subscriber_builder().create().map_err(fail("subscriber status"))?) } else { None };
        let particles_rx = if sub("particles") { Some(particles.subscriber_builder().create().map_err(fail("subscriber particles"))?) } else { None };
        let forces_rx = if sub("forces") { Some(forces.subscriber_builder().create().map_err(fail("subscriber forces"))?) } else { None };
        let porosity_rx = if sub("porosity") { Some(porosity.subscriber_builder().create().map_err(fail("subscriber porosity"))?) } else { None };
        let command_tx = if role == Role::Coupler { Some(command.publisher_builder().backpressure_strategy(BackpressureStrategy::RetryUntilDelivered).create().map_err(fail("publisher command"))?) } else { None };
        let status_tx = if role != Role::Coupler { Some(status.publisher_builder().backpressure_strategy(BackpressureStrategy::RetryUntilDelivered).create().map_err(fail("publisher status"))?) } else { None };
        Ok(Self {
            role,
            run: run.to_owned(),
            node,
            wake,
            notify,
            published: Cell::new(Instant::now()),
            ready: Cell::new(Instant::now()),
            busy: Cell::new(Duration::ZERO),
            notifying: Cell::new(Duration::ZERO),
            particles,
            forces,
            porosity,
            command_tx,
            command_rx,
            status_tx,
            status_rx,
            particles_tx: None,
            particles_rx,
            forces_tx: None,
            forces_rx,
            porosity_tx: None,
            porosity_rx,
        })
    }

    /// Wakes the readers of a message of kind `what`, just published.
    fn wake(&self, what: &str) -> Result<(), TransportError> {
        let published = Instant::now();
        self.published.set(published);
        self.busy.set(self.busy.get() + published.saturating_duration_since(self.ready.get()));
        for (role, notifier) in &self.notify {
            if readers(what).contains(role) {
                notifier.notify_with_custom_event_id(EventId::new(self.role as usize)).map_err(fail(format!("wake {}", role.name())))?;
            }
        }
        let done = Instant::now();
        self.notifying.set(self.notifying.get() + (done - published));
        self.ready.set(done);
        Ok(())
    }

    /// A wait for a peer just ended: the work toward the next publication starts now.
    pub fn mark_ready(&self) {
        self.ready.set(Instant::now());
    }

    /// Time spent working toward publications (from the end of a wait or notification to the
    /// publication: computing and writing messages) and time spent notifying readers.
    pub fn publishing(&self) -> (Duration, Duration) {
        (self.busy.get(), self.notifying.get())
    }

    /// Sleeps until a peer wakes this participant or `timeout` passes. Returns the event ids
    /// received (the sender's role for a message, [`HEARTBEAT_EVENT`] + role for a heartbeat),
    /// or `Err` on SIGINT/SIGTERM.
    pub fn wait(&self, timeout: Duration) -> Result<Vec<usize>, Interrupted> {
        let mut woken = Vec::new();
        let _ = self.wake.timed_wait(|e| woken.push(e.id.as_value()), timeout);
        if self.node.wait(Duration::ZERO).is_err() {
            return Err(Interrupted);
        }
        Ok(woken)
    }

    /// When this participant last published a message.
    pub fn published(&self) -> Instant {
        self.published.get()
    }

    pub fn send_command(&self, command: Command) -> Result<(), TransportError> {
        let tx = self.command_tx.as_ref().expect("only the coupler commands");
        tx.send_copy(command).map_err(fail("send command"))?;
        self.wake("command")
    }

    pub fn send_status(&self, status: Status) -> Result<(), TransportError> {
        let tx = self.status_tx.as_ref().expect("only solvers report status");
        tx.send_copy(status).map_err(fail("send status"))?;
        self.wake("status")
    }

    pub fn receive_command(&self) -> Result<Option<Command>, TransportError> {
        match self.command_rx.as_ref() {
            None => Ok(None),
            Some(rx) => Ok(rx.receive().map_err(fail("receive command"))?.map(|s| *s.payload())),
        }
    }

    pub fn receive_status(&self) -> Result<Option<Status>, TransportError> {
        match self.status_rx.as_ref() {
            None => Ok(None),
            Some(rx) => Ok(rx.receive().map_err(fail("receive status"))?.map(|s| *s.payload())),
        }
    }

    pub fn send_particles(&mut self, header: ParticlesHeader, disks: &[DiskState]) -> Result<(), TransportError> {
        if self.particles_tx.is_none() {
            self.particles_tx = Some(slice_publisher(&self.particles, disks.len(), "particles")?);
        }
        send_slice(self.particles_tx.as_ref().unwrap(), header, disks, "particles")?;
        self.wake("particles")
    }

    pub fn send_forces(&mut self, header: ForcesHeader, forces: &[DiskForce]) -> Result<(), TransportError> {
        if self.forces_tx.is_none() {
            self.forces_tx = Some(slice_publisher(&self.forces, forces.len(), "forces")?);
        }
        send_slice(self.forces_tx.as_ref().unwrap(), header, forces, "forces")?;
        self.wake("forces")
    }

    pub fn send_porosity(&mut self, header: PorosityHeader, phi: &[f64]) -> Result<(), TransportError> {
        if self.porosity_tx.is_none() {
            self.porosity_tx = Some(slice_publisher(&self.porosity, phi.len(), "porosity")?);
        }
        send_slice(self.porosity_tx.as_ref().unwrap(), header, phi, "porosity")?;
        self.wake("porosity")
    }

    pub fn receive_particles(&self) -> Result<Option<Received<ParticlesHeader, DiskState>>, TransportError> {
        Ok(take_slice!(self.particles_rx, "particles"))
    }

    pub fn receive_forces(&self) -> Result<Option<Received<ForcesHeader, DiskForce>>, TransportError> {
        Ok(take_slice!(self.forces_rx, "forces"))
    }

    pub fn receive_porosity(&self) -> Result<Option<Received<PorosityHeader, f64>>, TransportError> {
        Ok(take_slice!(self.porosity_rx, "porosity"))
    }
}

/// iceoryx2 logs warnings (e.g. "no config file") to stderr; keep only errors unless the user
/// asks for more with `IOX2_LOG_LEVEL`.
fn quiet_logs() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// SIGINT or SIGTERM was received.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interrupted;

fn slice_publisher<H: std::fmt::Debug + ZeroCopySend, T: std::fmt::Debug + ZeroCopySend>(
    service: &PortFactory<Ipc, [T], H>,
    len: usize,
    what: &str,
) -> Result<iceoryx2::port::publisher::Publisher<Ipc, [T], H>, TransportError> {
    service
        .publisher_builder()
        .initial_max_slice_len(len.max(1))
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .create()
        .map_err(fail(format!("publisher {what}")))
}

fn send_slice<H: std::fmt::Debug + ZeroCopySend + Copy + Default, T: std::fmt::Debug + ZeroCopySend + Copy>(
    tx: &iceoryx2::port::publisher::Publisher<Ipc, [T], H>,
    header: H,
    items: &[T],
    what: &str,
) -> Result<(), TransportError> {
    let mut sample = tx.loan_slice_uninit(items.len()).map_err(fail(format!("loan {what}")))?;
    *sample.user_header_mut() = header;
    let sample = sample.write_from_slice(items);
    sample.send().map_err(fail(format!("send {what}")))?;
    Ok(())
}

/// A thread that wakes the coupler every [`HEARTBEAT`] for the whole session (computing or
/// waiting), so that a frozen or killed process is told from a slow step (docs/protocol.md,
/// "Liveness"). It has its own node: iceoryx2 ports stay on the thread that made them. Dropping it
/// stops the thread at once (it waits on a channel, not in a sleep), so a solver's exit is not
/// delayed by up to a heartbeat period.
pub struct Heartbeat {
    stop: Option<std::sync::mpsc::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Heartbeat {
    pub fn start(run: &str, role: Role) -> Result<Self, TransportError> {
        let (tx, rx) = std::sync::mpsc::channel();
        let (stop, stopped) = std::sync::mpsc::channel::<()>();
        let run = run.to_owned();
        let thread = std::thread::spawn(move || {
            let setup = || -> Result<_, TransportError> {
                let name = NodeName::new(&format!("{}-heartbeat-{run}", role.name())).map_err(fail("node name"))?;
                let node = NodeBuilder::new().name(&name).signal_handling_mode(SignalHandlingMode::Disabled).create::<Ipc>().map_err(fail("create node"))?;
                let service = node.service_builder(&wake_name(&run, Role::Coupler)?).event().max_notifiers(8).max_listeners(2).max_nodes(8).open_or_create().map_err(fail("wake service of coupler"))?;
                let notifier = service.notifier_builder().create().map_err(fail("notifier"))?;
                Ok((node, service, notifier))
            };
            match setup() {
                Err(e) => {
                    let _ = tx.send(Err(e));
                }
                Ok((_node, _service, notifier)) => {
                    let _ = tx.send(Ok(()));
                    // Beat until the owner drops its sender: recv_timeout then returns at once.
                    loop {
                        let _ = notifier.notify_with_custom_event_id(EventId::new(HEARTBEAT_EVENT + role as usize));
                        if !matches!(stopped.recv_timeout(HEARTBEAT), Err(std::sync::mpsc::RecvTimeoutError::Timeout)) {
                            break;
                        }
                    }
                }
            }
        });
        rx.recv().map_err(fail("heartbeat thread"))??;
        Ok(Self { stop: Some(stop), thread: Some(thread) })
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Removes what dead nodes of any run left in shared memory; returns how many were cleaned.
pub fn remove_stale_nodes() -> usize {
    quiet_logs();
    let mut dead = Vec::new();
    let _ = Node::<Ipc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    dead.into_iter().filter(|v| v.clone().try_remove_stale_resources().is_ok()).count()
}

/// Removes the stale nodes, then waits up to `within` until no dead node of run `run` is left.
/// Another process's cleanup (a second run starting) may hold a dead node of this run while it
/// removes it, and our attempt on that node fails meanwhile: the run's exit waits for it, so that
/// nothing of the run is left in shared memory once the coupler has exited. Returns the dead
/// nodes of the run still there at `within` (normally none).
pub fn remove_stale_nodes_of_run(run: &str, within: Duration) -> Vec<String> {
    let deadline = Instant::now() + within;
    loop {
        remove_stale_nodes();
        let left = dead_nodes_of_run(run);
        if left.is_empty() || Instant::now() >= deadline {
            return left;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn dead_nodes_of_run(run: &str) -> Vec<String> {
    let suffix = format!("-{run}");
    let mut names = Vec::new();
    let _ = Node::<Ipc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(v) = &state {
            if let Some(n) = v.details().as_ref().map(|d| d.name().to_string()).filter(|n| n.ends_with(&suffix)) {
                names.push(n);
            }
        }
        CallbackProgression::Continue
    });
    names
}

/// Names of the live or dead nodes of run `run`.
pub fn nodes_of_run(run: &str) -> Vec<String> {
    quiet_logs();
    let mut names = Vec::new();
    let suffix = format!("-{run}");
    let _ = Node::<Ipc>::list(Config::global_config(), |state| {
        let name = match &state {
            NodeState::Alive(v) => v.details().as_ref().map(|d| d.name().to_string()),
            NodeState::Dead(v) => v.details().as_ref().map(|d| d.name().to_string()),
            _ => None,
        };
        if let Some(n) = name.filter(|n| n.ends_with(&suffix)) {
            names.push(n);
        }
        CallbackProgression::Continue
    });
    names
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{COMMAND_STEP, PHASE_FINAL, PROTOCOL_VERSION};

    #[test]
    fn messages_reach_their_readers_intact_and_a_closed_run_leaves_no_node() {
        let run = format!("test-{}", std::process::id());
        {
            let coupler = Link::open(&run, Role::Coupler).unwrap();
            let mut granular = Link::open(&run, Role::Granular).unwrap();
            let fluid = Link::open(&run, Role::Fluid).unwrap();
            let command = Command { protocol_version: PROTOCOL_VERSION, kind: COMMAND_STEP, step: 7, dt: 1e-3, ..Default::default() };
            coupler.send_command(command).unwrap();
            assert_eq!(granular.wait(Duration::from_secs(1)).unwrap(), vec![Role::Coupler as usize]);
            assert_eq!(granular.receive_command().unwrap(), Some(command));
            assert_eq!(fluid.receive_command().unwrap(), Some(command));
            let disks: Vec<DiskState> = (0..1000).map(|i| DiskState { position: [i as f64, -1.0], radius: 1e-3, grain: i, ..Default::default() }).collect();
            let header = ParticlesHeader { step: 7, phase: PHASE_FINAL, count: disks.len() as u32, ..Default::default() };
            granular.send_particles(header, &disks).unwrap();
            let got = fluid.receive_particles().unwrap().unwrap();
            assert_eq!((got.header, got.items.as_slice()), (header, disks.as_slice()));
            let recorded = coupler.receive_particles().unwrap().unwrap();
            assert_eq!(recorded.items, disks);
            // Lossless: BUFFER messages in a row all arrive, in order.
            for step in 0..BUFFER as u64 {
                granular.send_particles(ParticlesHeader { step, ..header }, &disks[..10]).unwrap();
            }
            for step in 0..BUFFER as u64 {
                assert_eq!(fluid.receive_particles().unwrap().unwrap().header.step, step);
            }
            assert!(nodes_of_run(&run).len() >= 3);
        }
        assert!(nodes_of_run(&run).is_empty(), "nodes left: {:?}", nodes_of_run(&run));
    }
}
