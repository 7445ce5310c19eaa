#!/usr/bin/env python3
"""A fluid solver for Grainflow written outside the workspace (docs/protocol.md, protocol 1).

It takes the fluid's place in a coupled run: it opens the run's iceoryx2 services, sends READY,
waits for START and answers every STEP with the porosity and the force on every disk, until
FINISH. Its "fluid" is a prescribed uniform state instead of a solved one:

- one node (one porosity value for the whole domain: 1, or ``--porosity``), so the disks do not
  change the fluid;
- the fluid velocity u_f is 0, or ``--flow UX UY``;
- the pressure is hydrostatic, ∇p = ρ_f g, so the pressure-gradient force is the buoyancy
  −V ρ_f g.

The drag is the Di Felice law of ``fluid/src/coupling/drag.rs`` with the implicit (Patankar)
coefficient of docs/protocol.md §7:

    F_drag = −γ_eff (a − u_f),  γ_eff = γ / (1 + Δt γ / m),
    a = u + Δt (g + F_p / m) for a free grain (contacts = 0), a = u for a grain held by contacts,
    γ = ½ ρ_f d (0.63 √Δu + 4.8 / s)² φ^(−β),  s = √(φ ρ_f d / η),  Δu = |u − u_f|,

and γ_eff = γ, a = u for an immobile disk (inverse_mass = 0). With the predictor–corrector flag
it sends f₀ (PREDICTED), takes the predicted disks, and sends α f₀ + (1 − α) f₁ (FINAL), f₁ being
the same law on the predicted disks.

Command line (the coupler appends everything from ``couple`` on; options of this script go
before it, in ``coupling.fluid_command``)::

    solver.py [--porosity PHI] [--flow UX UY] [--misbehave KIND [--misbehave-step N]]
              couple --run ID --scene FILE --coupling FILE --out DIR [--vtk-root DIR]
              [--startup-timeout S]

``--misbehave`` breaks the protocol on purpose, to test the coupler's checks (see ``MISBEHAVIOURS``).

Needs Python ≥ 3.11 (tomllib), ``iceoryx2==0.10.0`` (the version of the Rust crate) and numpy:
``python3 -m pip install iceoryx2==0.10.0 numpy``. Linux (it watches the coupler in /proc).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import sys
import threading
import time

try:
    import tomllib
except ImportError:  # Python < 3.11
    sys.exit("solver.py needs Python 3.11 or later (tomllib)")
try:
    import numpy as np
    import iceoryx2 as iox2
except ImportError as e:
    sys.exit(f"solver.py: {e}: install the packages with `python3 -m pip install iceoryx2==0.10.0 numpy`")

# --- Constants (docs/protocol.md §3.1, §5) -------------------------------------------------------

PROTOCOL_VERSION = 1
ROLE_COUPLER, ROLE_GRANULAR, ROLE_FLUID = 0, 1, 2
COMMAND_START, COMMAND_STEP, COMMAND_FINISH, COMMAND_ABORT = 1, 2, 3, 4
FLAG_OUTPUT, FLAG_FLUID, FLAG_PREDICTOR_CORRECTOR = 1, 2, 4
STATUS_READY, STATUS_DONE, STATUS_FAILED = 1, 2, 3
PHASE_FINAL, PHASE_PREDICTED = 0, 1
MESSAGE_BYTES = 232
BUFFER = 8
HEARTBEAT = 0.2  # s
HEARTBEAT_EVENT = 16
POLL = 0.1  # s: a waiting solver checks its coupler at least this often

MISBEHAVIOURS = {
    "wrong-size": "the forces payload has one element more than the header's count (= disks)",
    "wrong-count": "the forces header's count is one more than the disks (and the payload)",
    "nan": "the drag on disk 0 is NaN",
    "wrong-step": "the forces carry step n + 1 instead of n",
    "wrong-version": "READY with protocol_version 999",
    "silent": "after START: no heartbeat, no message, no answer; stays alive sleeping",
    "exit": "exits with code 3 at the step, without a status",
}

# --- Message layouts (docs/protocol.md §3): ctypes structures, natural alignment, no packing ---


class _Message(ctypes.Structure):
    """A protocol struct: iceoryx2 takes its type name from ``type_name()`` (§2.3)."""

    _type_name_ = ""

    @classmethod
    def type_name(cls) -> str:
        return cls._type_name_


Vec2 = ctypes.c_double * 2


class Command(_Message):
    _type_name_ = "grainflow::Command"
    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("dt", ctypes.c_double),
        ("flags", ctypes.c_uint32),
        ("disk_count", ctypes.c_uint32),
        ("alpha", ctypes.c_double),
        ("coupler_pid", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]


class Status(_Message):
    _type_name_ = "grainflow::Status"
    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("role", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("step", ctypes.c_uint64),
        ("disk_count", ctypes.c_uint32),
        ("node_count", ctypes.c_uint32),
        ("message", ctypes.c_uint8 * MESSAGE_BYTES),
    ]


class ParticlesHeader(_Message):
    _type_name_ = "grainflow::ParticlesHeader"
    _fields_ = [
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("phase", ctypes.c_uint32),
        ("count", ctypes.c_uint32),
        ("kinetic_energy", ctypes.c_double),
        ("substeps", ctypes.c_uint32),
        ("unconverged", ctypes.c_uint32),
    ]


class DiskState(_Message):
    _type_name_ = "grainflow::DiskState"
    _fields_ = [
        ("position", Vec2),
        ("velocity", Vec2),
        ("angular_velocity", ctypes.c_double),
        ("radius", ctypes.c_double),
        ("volume", ctypes.c_double),
        ("inverse_mass", ctypes.c_double),
        ("grain", ctypes.c_uint32),
        ("contacts", ctypes.c_uint32),
        ("grain_position", Vec2),
    ]


class ForcesHeader(_Message):
    _type_name_ = "grainflow::ForcesHeader"
    _fields_ = [
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("phase", ctypes.c_uint32),
        ("count", ctypes.c_uint32),
        ("newton_iterations", ctypes.c_uint32),
        ("converged", ctypes.c_uint32),
        ("residual", ctypes.c_double),
        ("solid_volume", ctypes.c_double),
        ("min_porosity", ctypes.c_double),
    ]


class DiskForce(_Message):
    _type_name_ = "grainflow::DiskForce"
    _fields_ = [("drag", Vec2), ("pressure", Vec2)]


class PorosityHeader(_Message):
    _type_name_ = "grainflow::PorosityHeader"
    _fields_ = [
        ("step", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("count", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]


# The sizes of §3: iceoryx2 refuses a port whose type name, size or alignment differ from the
# service's, so check them here, with a clear message, rather than at the first port.
for _t, _size in [(Command, 56), (Status, 264), (ParticlesHeader, 40), (DiskState, 88), (ForcesHeader, 56), (DiskForce, 32), (PorosityHeader, 24)]:
    assert ctypes.sizeof(_t) == _size and ctypes.alignment(_t) == 8, f"{_t.type_name()}: {ctypes.sizeof(_t)} bytes, alignment {ctypes.alignment(_t)}"

DISK_DTYPE = np.dtype(DiskState)  # structured: position (2,), velocity (2,), … grain_position (2,)
assert DISK_DTYPE.itemsize == 88


# --- Errors ---------------------------------------------------------------------------------


class SolverError(Exception):
    """A failure reported to the coupler as FAILED with this text."""


class Aborted(SolverError):
    def __init__(self):
        super().__init__("the coupler aborted the run")


def protocol_error(text: str) -> SolverError:
    return SolverError(f"protocol error: {text}")


def alive(pid: int) -> bool:
    """Whether process ``pid`` runs: /proc/<pid>/stat exists and its state is not Z, X, T or t (§5)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            stat = f.read()
    except OSError:
        return False
    rest = stat.rpartition(")")[2].strip()
    return bool(rest) and rest[0] not in "ZXTt"


# --- Transport (docs/protocol.md §2) --------------------------------------------------------


def service_name(run: str, what: str):
    return iox2.ServiceName.new(f"grainflow/{run}/{what}")


def pub_sub(node, run: str, what: str, payload, header=None):
    """Opens (or creates) a publish–subscribe service with the protocol's settings (§2.1)."""
    builder = node.service_builder(service_name(run, what)).publish_subscribe(payload)
    if header is not None:
        builder = builder.user_header(header)
    return (
        builder.enable_safe_overflow(False)
        .subscriber_max_buffer_size(BUFFER)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .max_publishers(4)
        .max_subscribers(4)
        .max_nodes(8)
        .open_or_create()
    )


def wake_service(node, run: str, role: str):
    """The event service that wakes ``role`` (§2.2)."""
    return node.service_builder(service_name(run, f"wake/{role}")).event().max_notifiers(8).max_listeners(2).max_nodes(8).open_or_create()


class Interrupted(SolverError):
    def __init__(self):
        super().__init__("interrupted by a signal (SIGINT or SIGTERM)")


class Link:
    """The fluid's ports: subscribers to ``command`` and ``particles``; publishers of ``status``,
    ``forces`` and ``porosity``; a listener on ``wake/fluid``; notifiers on the other two."""

    def __init__(self, run: str):
        self.run = run
        self.node = iox2.NodeBuilder.new().name(iox2.NodeName.new(f"fluid-{run}")).create(iox2.ServiceType.Ipc)
        node = self.node
        self.command = pub_sub(node, run, "command", Command)
        self.status = pub_sub(node, run, "status", Status)
        self.particles = pub_sub(node, run, "particles", iox2.Slice[DiskState], ParticlesHeader)
        self.forces = pub_sub(node, run, "forces", iox2.Slice[DiskForce], ForcesHeader)
        self.porosity = pub_sub(node, run, "porosity", iox2.Slice[ctypes.c_double], PorosityHeader)
        self.listener = wake_service(node, run, "fluid").listener_builder().create()
        self.wake_coupler = wake_service(node, run, "coupler").notifier_builder().create()
        self.wake_granular = wake_service(node, run, "granular").notifier_builder().create()
        # Subscribers before READY: history_size is 0, a message sent earlier would be lost.
        self.command_rx = self.command.subscriber_builder().create()
        self.particles_rx = self.particles.subscriber_builder().create()
        self.status_tx = self.status.publisher_builder().backpressure_strategy(iox2.BackpressureStrategy.RetryUntilDelivered).create()
        # Slice publishers are created at their first send, sized for that message.
        self.forces_tx = None
        self.porosity_tx = None

    def notify(self, *notifiers):
        for n in notifiers:
            n.notify_with_custom_event_id(iox2.EventId.new(ROLE_FLUID))

    def wait(self, timeout: float):
        """Sleeps until woken or ``timeout`` s; a SIGINT/SIGTERM caught by iceoryx2 is ``Interrupted``."""
        try:
            self.listener.timed_wait(iox2.Duration.from_secs_f64(timeout))
        except iox2.ListenerWaitError as e:  # a signal interrupts the wait itself: InterruptSignal
            if "Interrupt" in str(e):
                raise Interrupted() from None
            raise SolverError(f"iceoryx2: wait on wake/fluid: {e}") from None
        try:
            self.node.wait(iox2.Duration.from_millis(0))
        except iox2.NodeWaitFailure:
            raise Interrupted() from None

    def send_status(self, status: Status):
        self.status_tx.send_copy(status)
        self.notify(self.wake_coupler)

    def receive_command(self):
        sample = self.command_rx.receive()
        if sample is None:
            return None
        command = Command()
        ctypes.memmove(ctypes.byref(command), sample.payload_ptr, ctypes.sizeof(Command))
        sample.delete()
        return command

    def receive_particles(self):
        """``(header, elements, disks)`` copied out of shared memory, or None. ``elements`` is the
        payload's element count (``sample.header.number_of_elements``; ``Slice.len()`` is in bytes
        in iceoryx2 0.10.0), ``disks`` a numpy array of ``min(count, elements)`` DiskStates."""
        sample = self.particles_rx.receive()
        if sample is None:
            return None
        header = ParticlesHeader()
        ctypes.memmove(ctypes.byref(header), sample.user_header_ptr, ctypes.sizeof(ParticlesHeader))
        elements = sample.header.number_of_elements
        n = min(header.count, elements)
        raw = ctypes.string_at(sample.payload_ptr, n * DISK_DTYPE.itemsize)
        sample.delete()  # at most 2 samples may be held: copy and release
        return header, elements, np.frombuffer(raw, dtype=DISK_DTYPE).copy()

    @staticmethod
    def _send_slice(publisher, header, data: bytes, count: int):
        sample = publisher.loan_slice_uninit(count)
        ctypes.memmove(sample.user_header_ptr, ctypes.byref(header), ctypes.sizeof(header))
        ctypes.memmove(sample.payload_ptr, data, len(data))
        sample.assume_init().send()

    @staticmethod
    def _slice_publisher(service, count: int):
        return (
            service.publisher_builder()
            .initial_max_slice_len(max(count, 1))
            .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
            .backpressure_strategy(iox2.BackpressureStrategy.RetryUntilDelivered)
            .create()
        )

    def send_forces(self, header: ForcesHeader, forces: np.ndarray):
        """``forces``: (elements, 4) float64, each row drag x, y, pressure x, y (= DiskForce)."""
        forces = np.ascontiguousarray(forces, dtype=np.float64)
        count = forces.shape[0]
        if self.forces_tx is None:
            self.forces_tx = self._slice_publisher(self.forces, count)
        self._send_slice(self.forces_tx, header, forces.tobytes(), count)
        self.notify(self.wake_coupler, self.wake_granular)

    def send_porosity(self, header: PorosityHeader, phi: np.ndarray):
        phi = np.ascontiguousarray(phi, dtype=np.float64)
        if self.porosity_tx is None:
            self.porosity_tx = self._slice_publisher(self.porosity, phi.shape[0])
        self._send_slice(self.porosity_tx, header, phi.tobytes(), phi.shape[0])
        self.notify(self.wake_coupler)


class Heartbeat:
    """Notifies ``wake/coupler`` with event id 16 + 2 every 200 ms from a thread with its own node
    (``fluid-heartbeat-<run>``, signal handling off), from before READY to the end (§5)."""

    def __init__(self, run: str):
        self.run = run
        self.stop_event = threading.Event()
        self.started = threading.Event()
        self.error = None
        self.thread = threading.Thread(target=self._beat, name="heartbeat", daemon=True)
        self.thread.start()
        self.started.wait()
        if self.error is not None:
            raise SolverError(f"heartbeat: {self.error}")

    def _beat(self):
        try:
            # iceoryx2 ports stay in the thread that made them.
            name = iox2.NodeName.new(f"fluid-heartbeat-{self.run}")
            node = iox2.NodeBuilder.new().name(name).signal_handling_mode(iox2.SignalHandlingMode.Disabled).create(iox2.ServiceType.Ipc)
            notifier = wake_service(node, self.run, "coupler").notifier_builder().create()
        except Exception as e:  # reported by the constructor
            self.error = e
            self.started.set()
            return
        self.started.set()
        beat = iox2.EventId.new(HEARTBEAT_EVENT + ROLE_FLUID)
        while not self.stop_event.is_set():
            try:
                notifier.notify_with_custom_event_id(beat)
            except Exception:
                pass
            self.stop_event.wait(HEARTBEAT)
        del notifier, node

    def stop(self):
        self.stop_event.set()
        self.thread.join()


def status(kind: int, step: int, text: str, version: int = PROTOCOL_VERSION) -> Status:
    s = Status(protocol_version=version, role=ROLE_FLUID, kind=kind, pid=os.getpid(), step=step)
    data = text.encode("utf-8")[:MESSAGE_BYTES].decode("utf-8", "ignore").encode("utf-8")  # cut on a character boundary
    ctypes.memmove(s.message, data, len(data))
    return s


# --- Physics (docs/protocol.md §7, fluid/src/coupling/{drag,forces}.rs) -----------------------


class DragLaw:
    """Di Felice drag: γ = ½ ρ_f d (0.63 √Δu + 4.8/s)² φ^(−β), s = √(φ ρ_f d/η)."""

    def __init__(self, rho: float, eta: float, exponent):
        self.rho, self.eta = rho, eta
        self.fixed = None if exponent == "di_felice" else float(exponent["fixed"])

    def beta(self, phi_re):
        if self.fixed is not None:
            return np.full_like(phi_re, self.fixed)
        with np.errstate(divide="ignore"):
            log = np.log10(np.where(phi_re > 0.0, phi_re, 1.0))
        return np.where(phi_re > 0.0, 1.7 - 0.65 * np.exp(-0.5 * (1.5 - log) ** 2), 1.7)

    def gamma(self, slip, phi: float, diameter):
        s = np.sqrt(phi * self.rho * diameter / self.eta)
        beta = self.beta(phi * self.rho * slip * diameter / self.eta)
        return 0.5 * self.rho * diameter * (0.63 * np.sqrt(slip) + 4.8 / s) ** 2 * phi ** (-beta)


class UniformFluid:
    """A fluid at rest (or in uniform flow u_f) with one porosity and a hydrostatic pressure."""

    def __init__(self, law: DragLaw, gravity, porosity: float, flow):
        self.law = law
        self.gravity = np.asarray(gravity, dtype=np.float64)
        self.porosity = porosity
        self.flow = np.asarray(flow, dtype=np.float64)

    def forces(self, disks: np.ndarray, dt: float) -> np.ndarray:
        """(n, 4): the implicit drag and the pressure-gradient force −V ρ_f g on every disk."""
        u = disks["velocity"]
        slip = np.hypot(*(u - self.flow).T)
        gamma = self.law.gamma(slip, self.porosity, 2.0 * disks["radius"])
        m_inv = disks["inverse_mass"]
        pressure = -disks["volume"][:, None] * self.law.rho * self.gravity[None, :]
        free = np.where((disks["contacts"] == 0) & (m_inv != 0.0), dt, 0.0)
        target = u + free[:, None] * (self.gravity[None, :] + pressure * m_inv[:, None])
        gamma_eff = gamma / (1.0 + dt * gamma * m_inv)  # = γ for an immobile disk (1/m = 0)
        drag = -gamma_eff[:, None] * (target - self.flow[None, :])
        return np.hstack([drag, pressure])


def check_disks(disks: np.ndarray, step: int):
    """The fluid's checks of §6 on every disk (the mesh checks do not apply: there is no mesh)."""
    for i, d in enumerate(disks):
        checks = [
            ("position", d["position"], np.all(np.isfinite(d["position"])), "finite"),
            ("velocity", d["velocity"], np.all(np.isfinite(d["velocity"])), "finite"),
            ("radius", d["radius"], np.isfinite(d["radius"]) and d["radius"] > 0.0, "finite and > 0"),
            ("volume", d["volume"], np.isfinite(d["volume"]) and d["volume"] > 0.0, "finite and > 0"),
            ("inverse_mass", d["inverse_mass"], np.isfinite(d["inverse_mass"]) and d["inverse_mass"] >= 0.0, "finite and >= 0"),
        ]
        for field, value, ok, expected in checks:
            if not ok:
                raise SolverError(f"step {step}: disk {i}: {field} is {value} (expected {expected})")


# --- The session (docs/protocol.md §4) ------------------------------------------------------


class Solver:
    def __init__(self, args, law: DragLaw, gravity):
        self.args = args
        self.fluid = UniformFluid(law, gravity, args.porosity, args.flow)
        self.steps = 0
        self.coupler_pid = None
        self.start = None
        self.predictor_corrector = None
        self.disk_count = None
        self.forces_sent = 0
        # The run id is `<coupler pid>-<hex>` (§1): watch that pid already before START.
        head = args.run.split("-", 1)[0]
        self.run_pid = int(head) if head.isdigit() else None
        self.link = None
        self.heartbeat = None

    # Waiting.

    def poll(self, take, deadline=None, what="a message"):
        """Sleeps on the listener until ``take()`` yields, checking the coupler every POLL."""
        while True:
            value = take()
            if value is not None:
                return value
            if deadline is not None and time.monotonic() >= deadline:
                raise SolverError(f"no START command from the coupler within {self.args.startup_timeout:g} s")
            self.link.wait(POLL)
            pid = self.coupler_pid or self.run_pid
            if pid is not None and not alive(pid):
                raise SolverError(f"the coupler (pid {pid}) is gone")

    def next_command(self) -> Command:
        command = self.poll(self.link.receive_command)
        if command.kind == COMMAND_ABORT:
            raise Aborted()
        return command

    def particles(self, phase: int) -> np.ndarray:
        """The particles of the current step: FINAL at its start (step n), PREDICTED at its end (n + 1)."""

        def take():
            got = self.link.receive_particles()
            if got is not None:
                return ("particles", got)
            command = self.link.receive_command()
            return None if command is None else ("command", command)

        kind, got = self.poll(take)
        if kind == "command":
            if got.kind == COMMAND_ABORT:
                raise Aborted()
            raise protocol_error(f"command of kind {got.kind} for step {got.step} while waiting for particles")
        header, elements, disks = got
        step = self.steps + (1 if phase == PHASE_PREDICTED else 0)
        if header.step != step or header.phase != phase or header.count != elements or header.count != self.disk_count:
            raise protocol_error(
                f"particles of step {header.step} phase {header.phase} with {header.count} disks ({elements} sent), "
                f"expected step {step} phase {phase} with {self.disk_count}"
            )
        check_disks(disks, self.steps)
        return disks

    # The protocol.

    def connect(self):
        self.link = Link(self.args.run)
        self.heartbeat = Heartbeat(self.args.run)
        version = 999 if self.args.misbehave == "wrong-version" else PROTOCOL_VERSION
        ready = status(STATUS_READY, 0, f"external Python fluid (uniform, porosity {self.args.porosity:g})", version)
        ready.node_count = 1
        self.link.send_status(ready)
        deadline = time.monotonic() + self.args.startup_timeout
        start = self.poll(self.link.receive_command, deadline)
        if start.protocol_version != PROTOCOL_VERSION:
            raise protocol_error(f"the coupler speaks protocol version {start.protocol_version}, this solver {PROTOCOL_VERSION}")
        if start.kind == COMMAND_ABORT:
            raise Aborted()
        if start.kind != COMMAND_START:
            raise protocol_error(f"expected the START command (kind {COMMAND_START}), got kind {start.kind}")
        self.start = start
        self.coupler_pid = start.coupler_pid
        self.disk_count = start.disk_count
        self.predictor_corrector = bool(start.flags & FLAG_PREDICTOR_CORRECTOR)

    def serve(self):
        """The initial particles, then STEP … until FINISH."""
        if self.args.misbehave == "silent":
            self.go_silent()
        disks = self.particles(PHASE_FINAL)  # φ⁰: uniform, nothing to do
        while True:
            command = self.next_command()
            if command.kind == COMMAND_FINISH:
                return
            if command.kind != COMMAND_STEP:
                raise protocol_error(f"unexpected command kind {command.kind} at step {self.steps}")
            if command.step != self.steps:
                raise protocol_error(f"STEP {command.step} but {self.steps} steps are done")
            if self.steps > 0:
                disks = self.particles(PHASE_FINAL)
            if self.args.misbehave == "exit" and self.steps == self.args.misbehave_step:
                os._exit(3)
            self.advance(command, disks)

    def advance(self, command: Command, disks: np.ndarray):
        """One coupled step (§4.2): porosity(n), forces(n, PREDICTED) and forces(n, FINAL) with the
        predictor–corrector, else forces(n, FINAL)."""
        n, dt = command.step, command.dt
        corrector = bool(command.flags & FLAG_PREDICTOR_CORRECTOR)
        phi = np.array([self.fluid.porosity])
        self.link.send_porosity(PorosityHeader(step=n, time=command.time, count=1), phi)
        f0 = self.fluid.forces(disks, dt)
        self.publish(command, PHASE_PREDICTED if corrector else PHASE_FINAL, f0, disks)
        if corrector:
            predicted = self.particles(PHASE_PREDICTED)
            f1 = self.fluid.forces(predicted, dt)
            self.publish(command, PHASE_FINAL, command.alpha * f0 + (1.0 - command.alpha) * f1, predicted)
        self.steps += 1

    def publish(self, command: Command, phase: int, forces: np.ndarray, disks: np.ndarray):
        header = ForcesHeader(
            step=command.step,
            time=command.time,
            phase=phase,
            count=forces.shape[0],
            newton_iterations=0,
            converged=1,
            residual=0.0,
            solid_volume=float(np.sum(disks["volume"])),
            min_porosity=self.fluid.porosity,
        )
        # The first forces message of step `--misbehave-step` breaks the protocol on purpose.
        kind = self.args.misbehave if command.step == self.args.misbehave_step and phase == (PHASE_PREDICTED if self.predictor_corrector else PHASE_FINAL) else None
        if kind == "wrong-size":
            forces = np.vstack([forces, np.zeros((1, 4))])
        elif kind == "wrong-count":
            header.count += 1
        elif kind == "nan":
            forces = forces.copy()
            forces[0, 0] = math.nan
        elif kind == "wrong-step":
            header.step += 1
        self.link.send_forces(header, forces)
        self.forces_sent += 1

    def go_silent(self):
        """``--misbehave silent``: no heartbeat, no message, no answer, but alive (until the coupler
        kills it, or is gone itself)."""
        self.heartbeat.stop()
        while self.coupler_pid is None or alive(self.coupler_pid):
            time.sleep(POLL)
        os._exit(4)

    def done(self):
        self.link.send_status(status(STATUS_DONE, self.steps, "finished"))

    def failed(self, text: str):
        try:
            if self.link is not None:
                self.link.send_status(status(STATUS_FAILED, self.steps, text))
        except Exception:
            pass  # best effort: the coupler may be gone

    def close(self):
        if self.heartbeat is not None:
            self.heartbeat.stop()


def read_settings(args):
    """ρ_f, η and gravity from the fluid scene, the drag exponent from the coupling settings."""
    with open(args.scene, "rb") as f:
        scene = tomllib.load(f)
    fluid = scene.get("fluid", {})
    rho, eta = float(fluid["density"]), float(fluid["viscosity"])
    gravity = [float(g) for g in scene.get("gravity", [0.0, -9.81])]
    exponent = "di_felice"
    if args.coupling:
        with open(args.coupling, "rb") as f:
            exponent = tomllib.load(f).get("drag_exponent", "di_felice")
    if exponent != "di_felice" and not (isinstance(exponent, dict) and set(exponent) == {"fixed"}):
        raise SolverError(f"{args.coupling}: drag_exponent = {exponent!r}: expected \"di_felice\" or {{ fixed = b }}")
    if not (rho > 0 and eta > 0 and len(gravity) == 2):
        raise SolverError(f"{args.scene}: needs fluid.density > 0, fluid.viscosity > 0 and gravity = [gx, gy]")
    return rho, eta, gravity, exponent


def parse_args(argv):
    p = argparse.ArgumentParser(description="Uniform external fluid for a Grainflow coupled run (docs/protocol.md).")
    p.add_argument("mode", choices=["couple"], help="the coupler appends `couple` and the run's arguments")
    p.add_argument("--run", required=True, help="run id, `<coupler pid>-<hex>`")
    p.add_argument("--scene", required=True, help="the fluid scene TOML written by the coupler")
    p.add_argument("--coupling", help="the coupling settings TOML (drag_exponent)")
    p.add_argument("--out", required=True, help="folder of summary.json")
    p.add_argument("--vtk-root", help="unused: this solver writes no VTK frames")
    p.add_argument("--startup-timeout", type=float, default=60.0, help="READY → START (s)")
    p.add_argument("--porosity", type=float, default=1.0, help="the uniform porosity φ, in (0, 1] (default 1)")
    p.add_argument("--flow", type=float, nargs=2, default=[0.0, 0.0], metavar=("UX", "UY"), help="uniform fluid velocity (m/s, default 0 0)")
    p.add_argument("--misbehave", choices=sorted(MISBEHAVIOURS), help="break the protocol on purpose (tests): " + "; ".join(f"{k}: {v}" for k, v in MISBEHAVIOURS.items()))
    p.add_argument("--misbehave-step", type=int, default=2, help="the step of the misbehaviour (default 2)")
    args, unknown = p.parse_known_args(argv)
    if unknown:
        print(f"solver.py: ignoring the arguments {unknown}", file=sys.stderr)
    if not 0.0 < args.porosity <= 1.0:
        p.error(f"--porosity {args.porosity}: expected a value in (0, 1]")
    return args


def write_summary(args, solver, status_text, started, settings):
    rho, eta, gravity, exponent = settings if settings else (None, None, None, None)
    summary = {
        "solver": "examples/external_fluid/solver.py (uniform fluid, Python)",
        "status": status_text,
        "steps": solver.steps if solver else 0,
        "disks": solver.disk_count if solver else None,
        "predictor_corrector": solver.predictor_corrector if solver else None,
        "porosity": args.porosity,
        "flow": list(args.flow),
        "density": rho,
        "viscosity": eta,
        "gravity": gravity,
        "drag_exponent": exponent,
        "forces_messages": solver.forces_sent if solver else 0,
        "wall_seconds": time.monotonic() - started,
    }
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "summary.json")
    with open(path + ".tmp", "w") as f:
        json.dump(summary, f, indent=2)
    os.replace(path + ".tmp", path)


def main(argv) -> int:
    started = time.monotonic()
    args = parse_args(argv)
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    solver = None
    settings = None
    try:
        settings = read_settings(args)
        rho, eta, gravity, exponent = settings
        solver = Solver(args, DragLaw(rho, eta, exponent), gravity)
        solver.connect()
        solver.serve()
    except Exception as e:  # SolverError, and any other error (a file, a key, iceoryx2)
        text = str(e) if isinstance(e, SolverError) else f"{type(e).__name__}: {e}"
        print(f"external fluid: error: {text}", file=sys.stderr)
        if solver is not None:
            solver.failed(text)
        write_summary(args, solver, f"failed: {text}", started, settings)
        if solver is not None:
            solver.close()
        return 1
    write_summary(args, solver, "finished", started, settings)
    solver.done()
    solver.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
