//! The one serve loop of a solver process: connect ([`Session::connect`]), run the solver's
//! start phase, then for every STEP the solver's phases of [`Phase::of_step`] — wait for the
//! phase's input, check it, [`Participant::advance`], publish the outbox — until FINISH; on any
//! failure tell the coupler (FAILED with the reason). Both built-in adapters and any Rust solver
//! call [`serve`]; the solver library stays free of the transport.

use crate::participant::{Input, Outbox, Participant, Phase, Slot};
use crate::protocol::*;
use crate::session::{Session, SessionError};
use crate::transport::{Link, Received, TransportError};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Session(#[from] SessionError),
    /// The solver itself failed (its scene, its numerics, its files).
    #[error("{0}")]
    Solver(Box<dyn std::error::Error + Send + Sync>),
}

impl ServeError {
    pub fn solver(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        ServeError::Solver(Box::new(e))
    }
}

/// Takes part in run `run` as `participant` until the coupler's FINISH (see the module's
/// documentation); `finalize` is called in every case, with the session's timing once connected.
pub fn serve<P: Participant>(participant: &mut P, run: &str, startup_timeout: Duration) -> Result<(), ServeError> {
    let ready = participant.ready();
    let session = match Session::connect(run, P::ROLE, ready.disk_count, ready.node_count, &ready.description, startup_timeout) {
        Ok(session) => session,
        Err(e) => {
            let _ = participant.finalize(&format!("failed: {e}"), None);
            return Err(e.into());
        }
    };
    let mut server = Server { session, out: Outbox::default(), step: 0, disk_count: ready.disk_count };
    let outcome = server.run(participant);
    let status = match &outcome {
        Ok(()) => "finished".to_string(),
        Err(e) => {
            server.session.failed(server.step, &e.to_string());
            format!("failed: {e}")
        }
    };
    let finalized = participant.finalize(&status, Some(server.session.timing()));
    outcome?;
    finalized.map_err(ServeError::solver)?;
    server.session.done(server.step, "finished")?;
    Ok(())
}

struct Server {
    session: Session,
    out: Outbox,
    /// Steps completed.
    step: u64,
    /// The run's disks (the granular solver's count; the fluid's is 0 and is taken from START).
    disk_count: u32,
}

/// A received message, kept until the phase that takes it has run.
enum Taken {
    None,
    Particles(Received<ParticlesHeader, DiskState>),
    Forces(Received<ForcesHeader, DiskForce>),
}

impl Server {
    fn run<P: Participant>(&mut self, participant: &mut P) -> Result<(), ServeError> {
        let start = self.session.start;
        if self.disk_count == 0 {
            self.disk_count = start.disk_count;
        }
        for phase in Phase::START.into_iter().filter(|p| p.role() == P::ROLE) {
            self.phase(participant, phase, &start)?;
        }
        loop {
            let command = self.session.next_command()?;
            match command.kind {
                COMMAND_FINISH => return Ok(()),
                COMMAND_STEP if command.step == self.step => {
                    for phase in Phase::of_step(command.flags).filter(|p| p.role() == P::ROLE) {
                        self.phase(participant, phase, &command)?;
                    }
                    self.step += 1;
                    if command.flags & FLAG_OUTPUT != 0 {
                        participant.write_frame().map_err(ServeError::solver)?;
                    }
                }
                COMMAND_STEP => return Err(protocol(format!("STEP {} but {} steps are done", command.step, self.step))),
                kind => return Err(protocol(format!("unexpected command kind {kind} at step {}", self.step))),
            }
        }
    }

    /// One phase: its input awaited and checked, the participant's advance, its outbox sent.
    fn phase<P: Participant>(&mut self, participant: &mut P, phase: Phase, command: &Command) -> Result<(), ServeError> {
        let taken = match phase.input(command.step, command.flags) {
            Some(slot) => self.receive(slot)?,
            None => Taken::None,
        };
        let input = match &taken {
            Taken::None => Input::None,
            Taken::Particles(r) => Input::Particles(&r.header, &r.items),
            Taken::Forces(r) => Input::Forces(&r.header, &r.items),
        };
        self.out.clear();
        participant.advance(phase, command, input, &mut self.out).map_err(ServeError::solver)?;
        self.publish()
    }

    /// Waits for the message `slot` and checks its step, phase and counts (forces also: finite).
    fn receive(&self, slot: Slot) -> Result<Taken, ServeError> {
        let disks = self.disk_count as usize;
        match slot {
            Slot::Particles { step, phase } => {
                let received = self.session.wait_for("particles", Link::receive_particles)?;
                let h = &received.header;
                if h.step != step || h.phase != phase || h.count as usize != received.items.len() {
                    let (sent, got) = (received.items.len(), h.count);
                    return Err(protocol(format!("particles of step {} phase {} with {got} disks ({sent} sent), expected step {step} phase {phase}", h.step, h.phase)));
                }
                Ok(Taken::Particles(received))
            }
            Slot::Forces { step, phase } => {
                let received = self.session.wait_for("forces", Link::receive_forces)?;
                let h = &received.header;
                if h.step != step || h.count as usize != disks || received.items.len() != disks {
                    return Err(protocol(format!("forces of step {} for {} disks ({} sent), expected step {step} for {disks}", h.step, h.count, received.items.len())));
                }
                if h.phase != phase {
                    return Err(protocol(format!("step {step}: forces of phase {}, expected phase {phase}", h.phase)));
                }
                if let Some(i) = received.items.iter().position(|f| !f.is_finite()) {
                    return Err(protocol(format!("step {step}: the force on disk {i} is not finite")));
                }
                Ok(Taken::Forces(received))
            }
            Slot::Porosity { .. } => Err(protocol("no solver takes the porosity".into())),
        }
    }

    fn publish(&mut self) -> Result<(), ServeError> {
        let (link, out) = (&mut self.session.link, &self.out);
        let sent: Result<(), TransportError> = (|| {
            if let Some(h) = out.particles {
                link.send_particles(h, &out.disks)?;
            }
            if let Some(h) = out.porosity {
                link.send_porosity(h, &out.phi)?;
            }
            if let Some(h) = out.forces {
                link.send_forces(h, &out.disk_forces)?;
            }
            Ok(())
        })();
        Ok(sent.map_err(SessionError::from)?)
    }
}

fn protocol(message: String) -> ServeError {
    ServeError::Session(SessionError::Protocol(message))
}
