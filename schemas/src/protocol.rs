//! The co-simulation protocol's messages (docs/design.md §5; layouts, order and handshake in
//! `docs/protocol.md`). Every type is `#[repr(C)]` with explicit padding, so that its layout is
//! the same in any language; its `type_name` is the name iceoryx2 checks when a port opens a
//! service. Units are SI; in 2D a "volume" is an area per metre of depth (m²) and a force is per
//! metre of depth (N/m).

#[cfg(feature = "transport")]
use iceoryx2::prelude::ZeroCopySend;

/// Bumped whenever a layout, a service or the order of messages changes. Checked in the
/// handshake: a solver whose [`Status::protocol_version`] differs is refused.
pub const PROTOCOL_VERSION: u32 = 1;

/// Which participant a message comes from or is meant for.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Coupler = 0,
    Granular = 1,
    Fluid = 2,
}

impl Role {
    pub fn from_u32(value: u32) -> Option<Self> {
        [Role::Coupler, Role::Granular, Role::Fluid].into_iter().find(|r| *r as u32 == value)
    }

    pub fn name(self) -> &'static str {
        match self {
            Role::Coupler => "coupler",
            Role::Granular => "granular",
            Role::Fluid => "fluid",
        }
    }
}

/// State of one disk at the time of its header, as the fluid needs it (88 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "transport", derive(ZeroCopySend))]
#[cfg_attr(feature = "transport", type_name("grainflow::DiskState"))]
pub struct DiskState {
    /// Centre of the disk (m).
    pub position: [f64; 2],
    /// Velocity of the disk's centre, v_grain + ω × r (m/s).
    pub velocity: [f64; 2],
    /// Angular velocity of its grain (rad/s).
    pub angular_velocity: f64,
    /// Radius (m).
    pub radius: f64,
    /// Volume the fluid sees (m², area per metre of depth, times the scene's volume scale).
    pub volume: f64,
    /// Inverse of the disk's share of its grain's mass, 1/(m_grain · its area / grain area) (m/kg),
    /// the mass of the implicit (Patankar) drag.
    pub inverse_mass: f64,
    /// Index of the grain the disk belongs to.
    pub grain: u32,
    /// Touching contacts of its grain (gap within the contact tolerance): 0 for a free grain.
    /// The implicit drag predicts no acceleration from gravity and pressure for a grain held by
    /// contacts (their reaction, unknown to the fluid, balances them).
    pub contacts: u32,
    /// Centre of the disk's grain (m), the point the force's torque is taken about.
    pub grain_position: [f64; 2],
}

/// Interaction force of the fluid on one disk, applied at the disk's centre (32 bytes).
/// The force on the fluid is exactly minus the sum of these.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "transport", derive(ZeroCopySend))]
#[cfg_attr(feature = "transport", type_name("grainflow::DiskForce"))]
pub struct DiskForce {
    /// Drag with the implicit (Patankar) coefficient (N/m): −γ_eff [(u_p − u_f) + Δt W/m], W the
    /// load m g + F_pressure of a free grain, 0 for a grain held by contacts.
    pub drag: [f64; 2],
    /// Pressure-gradient force (buoyancy included), −V_p ∇p (N/m).
    pub pressure: [f64; 2],
}

impl DiskForce {
    /// Every component finite: forces from a foreign solver are checked before use.
    pub fn is_finite(&self) -> bool {
        self.drag.iter().chain(&self.pressure).all(|v| v.is_finite())
    }
}

/// Header of a [`DiskState`] slice (40 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "transport", derive(ZeroCopySend))]
#[cfg_attr(feature = "transport", type_name("grainflow::ParticlesHeader"))]
pub struct ParticlesHeader {
    /// The state is at the end of step `step - 1`, i.e. at t = `time` (step 0: the initial state).
    pub step: u64,
    /// Simulated time of the state (s).
    pub time: f64,
    /// [`PHASE_FINAL`] or [`PHASE_PREDICTED`].
    pub phase: u32,
    /// Number of disks in the slice (read it from here, not from the slice's byte length).
    pub count: u32,
    /// Kinetic energy of the grains per unit mass (J/kg), the measure of the rest criterion.
    pub kinetic_energy: f64,
    /// Granular sub-steps taken in the step, and of them how many did not converge.
    pub substeps: u32,
    pub unconverged: u32,
}

/// The message is the step's result.
pub const PHASE_FINAL: u32 = 0;
/// The message is a prediction (predictor–corrector): the grains advanced with the predicted
/// forces and were then restored.
pub const PHASE_PREDICTED: u32 = 1;

/// Header of a [`DiskForce`] slice (56 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "transport", derive(ZeroCopySend))]
#[cfg_attr(feature = "transport", type_name("grainflow::ForcesHeader"))]
pub struct ForcesHeader {
    /// The forces hold over step `step`, from t = `time` to `time` + dt.
    pub step: u64,
    pub time: f64,
    /// [`PHASE_PREDICTED`]: forces f₀ for the grains' prediction; [`PHASE_FINAL`]: the forces
    /// to advance with (α f₀ + (1 − α) f₁ with the predictor–corrector, else f₀).
    pub phase: u32,
    pub count: u32,
    /// Newton iterations of the fluid step, and whether it converged (1) or not (0).
    pub newton_iterations: u32,
    pub converged: u32,
    /// ‖R‖₂ after the last Newton update.
    pub residual: f64,
    /// Solid volume seen by the fluid, Σ_i (1 − φ_i) ∫N_i (m²).
    pub solid_volume: f64,
    /// Smallest nodal porosity.
    pub min_porosity: f64,
}

/// Header of the nodal porosity slice (`f64` per fluid node, 24 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "transport", derive(ZeroCopySend))]
#[cfg_attr(feature = "transport", type_name("grainflow::PorosityHeader"))]
pub struct PorosityHeader {
    pub step: u64,
    pub time: f64,
    pub count: u32,
    pub reserved: u32,
}

/// What the coupler asks for ([`Command::kind`]).
pub const COMMAND_START: u32 = 1;
pub const COMMAND_STEP: u32 = 2;
pub const COMMAND_FINISH: u32 = 3;
pub const COMMAND_ABORT: u32 = 4;

/// [`Command::flags`]: write an output frame at the end of the step (at t + dt).
pub const FLAG_OUTPUT: u32 = 1;
/// [`Command::flags`]: the run has a fluid (without it the grains advance with no fluid force).
pub const FLAG_FLUID: u32 = 2;
/// [`Command::flags`]: predictor–corrector step.
pub const FLAG_PREDICTOR_CORRECTOR: u32 = 4;

/// The coupler's orders (56 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "transport", derive(ZeroCopySend))]
#[cfg_attr(feature = "transport", type_name("grainflow::Command"))]
pub struct Command {
    pub protocol_version: u32,
    /// One of `COMMAND_*`.
    pub kind: u32,
    /// Step index n: advance from t = `time` to `time` + `dt`.
    pub step: u64,
    pub time: f64,
    /// Coupling (fluid) step (s).
    pub dt: f64,
    /// `FLAG_*` bits.
    pub flags: u32,
    /// Disks of the run (sent with [`COMMAND_START`]).
    pub disk_count: u32,
    /// Predictor–corrector weight α of f₀ (docs/design.md §4.4).
    pub alpha: f64,
    /// Process id of the coupler: a solver whose coupler is gone stops.
    pub coupler_pid: u32,
    pub reserved: u32,
}

/// [`Status::kind`]: ready for the run (the handshake), done, failed.
pub const STATUS_READY: u32 = 1;
pub const STATUS_DONE: u32 = 2;
pub const STATUS_FAILED: u32 = 3;

/// Length of [`Status::message`].
pub const MESSAGE_BYTES: usize = 232;

/// A solver's handshake, completion and failure reports (264 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "transport", derive(ZeroCopySend))]
#[cfg_attr(feature = "transport", type_name("grainflow::Status"))]
pub struct Status {
    pub protocol_version: u32,
    /// [`Role`] of the sender.
    pub role: u32,
    /// `STATUS_*`.
    pub kind: u32,
    /// Process id of the sender (the coupler watches it).
    pub pid: u32,
    /// Last step the sender completed.
    pub step: u64,
    /// With [`STATUS_READY`]: disks (granular) or fluid nodes (fluid) of the run.
    pub disk_count: u32,
    pub node_count: u32,
    /// UTF-8, NUL-padded: the failure, or a short description of the solver.
    pub message: [u8; MESSAGE_BYTES],
}

impl Status {
    pub fn new(role: Role, kind: u32, step: u64, text: &str) -> Self {
        let mut message = [0u8; MESSAGE_BYTES];
        let mut end = text.len().min(MESSAGE_BYTES);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        message[..end].copy_from_slice(&text.as_bytes()[..end]);
        Self { protocol_version: PROTOCOL_VERSION, role: role as u32, kind, pid: std::process::id(), step, disk_count: 0, node_count: 0, message }
    }

    pub fn text(&self) -> String {
        let end = self.message.iter().position(|&b| b == 0).unwrap_or(MESSAGE_BYTES);
        String::from_utf8_lossy(&self.message[..end]).into_owned()
    }
}

/// The protocol's plain-old-data types: `#[repr(C)]`, `Copy`, every byte initialised (padding is
/// explicit), so their bytes are their wire and log format.
pub trait Pod: Copy + 'static {}
impl Pod for DiskState {}
impl Pod for DiskForce {}
impl Pod for ParticlesHeader {}
impl Pod for ForcesHeader {}
impl Pod for PorosityHeader {}
impl Pod for Command {}
impl Pod for Status {}
impl Pod for f64 {}

/// The bytes of a slice of protocol values, as sent and recorded.
pub fn bytes_of<T: Pod>(items: &[T]) -> &[u8] {
    // SAFETY: T is repr(C) plain data without implicit padding (Pod), so every byte is initialised.
    unsafe { std::slice::from_raw_parts(items.as_ptr().cast::<u8>(), std::mem::size_of_val(items)) }
}

/// Protocol values read back from recorded bytes; `None` if the length is not a whole number of
/// values.
pub fn from_bytes<T: Pod + Default>(bytes: &[u8]) -> Option<Vec<T>> {
    let size = std::mem::size_of::<T>();
    if size == 0 || bytes.len() % size != 0 {
        return None;
    }
    let mut items = vec![T::default(); bytes.len() / size];
    // SAFETY: the destination has exactly bytes.len() bytes, T is plain data, and any bit
    // pattern is a valid value of it (integers and floats only).
    unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), items.as_mut_ptr().cast::<u8>(), bytes.len()) };
    Some(items)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, size_of};

    /// The sizes documented in docs/protocol.md: a foreign solver relies on them.
    #[test]
    fn layouts_have_the_documented_sizes() {
        assert_eq!(size_of::<DiskState>(), 88);
        assert_eq!(size_of::<DiskForce>(), 32);
        assert_eq!(size_of::<ParticlesHeader>(), 40);
        assert_eq!(size_of::<ForcesHeader>(), 56);
        assert_eq!(size_of::<PorosityHeader>(), 24);
        assert_eq!(size_of::<Command>(), 56);
        assert_eq!(size_of::<Status>(), 264);
        assert_eq!(align_of::<DiskState>(), 8);
    }

    #[test]
    fn status_text_is_truncated_on_a_character_boundary() {
        let long = "é".repeat(200);
        let s = Status::new(Role::Fluid, STATUS_FAILED, 3, &long);
        assert!(s.text().chars().all(|c| c == 'é'));
        assert_eq!(s.text().len(), MESSAGE_BYTES);
    }
}
