//! The MCAP log of a coupled run (docs/design.md §5): every message the participants exchange, with
//! its exact bytes, so that either solver can be re-run alone against the other's recorded
//! messages and compared bit for bit with its own.
//!
//! # File layout
//!
//! - Header profile `grainflow`. One Metadata record named `grainflow` with the keys
//!   `protocol_version`, `scene` (the resolved scene TOML text), `run`, and the run's extra keys.
//! - One channel per service of [`crate::transport`]: `command`, `status`, `particles`, `forces`,
//!   `porosity`. Message encoding `grainflow-repr-c` (no well-known MCAP encoding exists for raw
//!   C structs); channel metadata `protocol_version`.
//! - Each channel has a schema of encoding `grainflow-layout-json`, named after its types
//!   (`grainflow::Command`, `grainflow::ParticlesHeader+[grainflow::DiskState]`, ...), whose data
//!   is a JSON description of the payload: `protocol_version`, `byte_order`, `payload` (in words),
//!   `header` and, for slice messages, `element`, each with `type`, `size`, `align` and `fields`
//!   `[{name, type ("f64", "u32", "f64[2]", "u8[232]"...), offset, unit}]`. Offsets come from
//!   `offset_of!` and types from the fields themselves, so the schema cannot drift from the structs.
//! - A message's payload is exactly the bytes sent: a fixed message's struct ([`bytes_of`]), or a
//!   slice message's header immediately followed by its `count` elements (every header size is a
//!   multiple of 8, so the elements stay aligned to their header).
//! - `sequence` is the header's step (saturating at `u32::MAX`); `publish_time` the simulated time
//!   in ns (the header's time × 1e9, rounded; 0 for a [`Status`], which carries no time);
//!   `log_time` the wall-clock ns since the Unix epoch given by the recorder's caller.
//!
//! # Compression
//!
//! Chunks are zstd-compressed: the mcap writer's default, better than lz4, and read by every MCAP
//! reader (Python `mcap` installs `zstandard`). mcap 0.26 builds its bundled zstd and lz4 C sources
//! with the `cc` crate, so no system library is needed beyond the C compiler.
//!
//! The rule: compression must stay off the coupled step's critical path and take as little CPU
//! as it can, since on a small machine what the coupler spends is taken from the solvers. So it
//! runs on the recording thread (`compression_threads(0)`: zstd's workers would compete with the
//! solvers for the cores), a step's messages are only copied as they arrive and are compressed
//! together in [`Recorder::end_step`], which the coupler calls right after sending the next STEP
//! (while the solvers compute), and the level is [`ZSTD_LEVEL`] = 1, not the writer's default 3
//! (about half the CPU for a log a few percent larger). The measurements are in
//! `docs/performance.md` ("The MCAP log's compression").
//!
//! # A run that fails
//!
//! Chunks are built in memory (`disable_seeking`) and written whole, so the file on disk is
//! always a sequence of complete records, possibly followed by a partly written one.
//! [`Recorder::end_step`] writes the step's messages into its chunk, closes it and flushes it to
//! the operating system; [`Recorder::finish`], or dropping the recorder (which writes the pending
//! messages; the mcap writer then finishes the file on drop, ignoring errors), writes the summary
//! and footer, so a coupler that returns early on an error leaves a file any MCAP reader opens,
//! with every step recorded before the fault. A killed process leaves the file without its
//! footer: [`Log::open`] then reads the complete records and reports [`Log::truncated`].
//!
//! # Reading a log
//!
//! [`Log`] is the library API for users' own analysis (and for `coupler replay`): it opens a
//! file, checks it whole (records, chunk CRCs, summary, metadata, protocol version: every error
//! names the file), and iterates the typed messages in file order, each with its raw payload for
//! bit-for-bit comparisons. The scene the run used is in its metadata.
//!
//! ```no_run
//! use schemas::protocol::PHASE_FINAL;
//! use schemas::record::{Log, Message, Topic};
//!
//! # fn main() -> Result<(), schemas::record::RecordError> {
//! let log = Log::open(std::path::Path::new("out/default/exchange.mcap"))?;
//! let meta = log.metadata(); // scene_toml, run, protocol_version, extra ("name")
//! println!("run {} of protocol {} (truncated: {})", meta.run, meta.protocol_version, log.truncated());
//! for logged in log.messages() {
//!     let logged = logged?; // topic, sequence, log_time, publish_time, message, payload
//!     match &logged.message {
//!         Message::Particles(header, disks) if header.phase == PHASE_FINAL => {
//!             let lowest = disks.iter().map(|d| d.position[1]).fold(f64::INFINITY, f64::min);
//!             println!("t = {} s: {} disks, lowest centre at {lowest} m", header.time, disks.len());
//!         }
//!         Message::Forces(header, forces) => println!("step {}: {} forces", header.step, forces.len()),
//!         _ => assert!(Topic::ALL.contains(&logged.topic)),
//!     }
//! }
//! # Ok(())
//! # }
//! ```

use crate::protocol::{bytes_of, from_bytes, Command, DiskForce, DiskState, ForcesHeader, ParticlesHeader, Pod, PorosityHeader, Status, PROTOCOL_VERSION};
use iceoryx2::prelude::ZeroCopySend;
use mcap::records::{op, MessageHeader, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{McapError, MAGIC};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File};
use std::io::BufWriter;
use std::mem::{align_of, offset_of, size_of, size_of_val};
use std::path::{Path, PathBuf};

/// The MCAP header's profile.
pub const PROFILE: &str = "grainflow";
/// Name of the run's Metadata record.
pub const METADATA_NAME: &str = "grainflow";
/// Message encoding of every channel: the `#[repr(C)]` bytes of the protocol's types.
pub const MESSAGE_ENCODING: &str = "grainflow-repr-c";
/// Schema encoding: a JSON description of the payload's layout.
pub const SCHEMA_ENCODING: &str = "grainflow-layout-json";
/// Largest record or decompressed chunk [`Log::open`] accepts (1 GiB, 12 million disks in one
/// message), so that a corrupted length cannot make it allocate without bound.
const READ_LIMIT: usize = 1 << 30;

const KEY_VERSION: &str = "protocol_version";
const KEY_SCENE: &str = "scene";
const KEY_RUN: &str = "run";

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {source}", file.display())]
    Io { file: PathBuf, source: std::io::Error },
    #[error("{}: writing MCAP: {}", file.display(), describe(.source))]
    Write { file: PathBuf, source: McapError },
    #[error("{}: not an MCAP file (no MCAP magic at its start)", file.display())]
    NotMcap { file: PathBuf },
    #[error("{}: corrupt {kind} at byte {offset}: {detail}", file.display())]
    Corrupt { file: PathBuf, offset: usize, kind: &'static str, detail: String },
    #[error("{}: bad summary section: {detail}", file.display())]
    Summary { file: PathBuf, detail: String },
    #[error("{}: no `{METADATA_NAME}` metadata record: not a Grainflow log", file.display())]
    MissingMetadata { file: PathBuf },
    #[error("{}: metadata key `{key}`: {detail}", file.display())]
    BadMetadata { file: PathBuf, key: String, detail: String },
    #[error("{}: recorded with protocol version {found}, this build reads version {expected}", file.display())]
    Version { file: PathBuf, found: u32, expected: u32 },
    #[error("{}: message {sequence} on channel {channel}: not a Grainflow topic of encoding `{MESSAGE_ENCODING}`", file.display())]
    Channel { file: PathBuf, sequence: u32, channel: String },
    #[error("{}: {topic} message {sequence}: payload of {found} bytes, expected {expected} (header + count × element)", file.display())]
    Size { file: PathBuf, topic: Topic, sequence: u32, expected: usize, found: usize },
}

fn io_error(file: &Path) -> impl FnOnce(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Io { file: file.to_owned(), source }
}

fn write_error(file: &Path) -> impl FnOnce(McapError) -> RecordError + '_ {
    move |source| RecordError::Write { file: file.to_owned(), source }
}

/// An mcap error with its chain of causes (a parse error's cause says what was wrong).
fn describe(error: &McapError) -> String {
    let mut text = error.to_string();
    let mut cause = std::error::Error::source(error);
    while let Some(c) = cause {
        text.push_str(&format!(": {c}"));
        cause = c.source();
    }
    text
}

fn corrupt(file: &Path, offset: usize, opcode: Option<u8>, detail: String) -> RecordError {
    let kind = match opcode {
        Some(op::CHUNK) => "chunk",
        Some(op::MESSAGE) => "message",
        Some(op::SCHEMA) => "schema",
        Some(op::CHANNEL) => "channel",
        Some(op::METADATA) => "metadata record",
        _ => "record",
    };
    RecordError::Corrupt { file: file.to_owned(), offset, kind, detail }
}

/// The services of [`crate::transport`], one channel each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    Command,
    Status,
    Particles,
    Forces,
    Porosity,
}

impl Topic {
    pub const ALL: [Topic; 5] = [Topic::Command, Topic::Status, Topic::Particles, Topic::Forces, Topic::Porosity];

    /// The channel's topic, the name of the service in [`crate::transport`].
    pub fn name(self) -> &'static str {
        match self {
            Topic::Command => "command",
            Topic::Status => "status",
            Topic::Particles => "particles",
            Topic::Forces => "forces",
            Topic::Porosity => "porosity",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The payload's header (or fixed struct) and, for a slice message, its element.
    fn layouts(self) -> (Layout, Option<Layout>) {
        match self {
            Topic::Command => (command_layout(), None),
            Topic::Status => (status_layout(), None),
            Topic::Particles => (particles_header_layout(), Some(disk_state_layout())),
            Topic::Forces => (forces_header_layout(), Some(disk_force_layout())),
            Topic::Porosity => (porosity_header_layout(), Some(porosity_layout())),
        }
    }

    /// The schema's name and JSON data.
    fn schema(self) -> (String, Vec<u8>) {
        let (header, element) = self.layouts();
        let name = match &element {
            None => header.type_name.to_owned(),
            Some(e) => format!("{}+[{}]", header.type_name, e.type_name),
        };
        let payload = match element {
            None => "the struct's bytes",
            Some(_) => "the header's bytes, immediately followed by `count` elements (count: the header's `count` field)",
        };
        let byte_order = if cfg!(target_endian = "little") { "little-endian" } else { "big-endian" };
        let doc = SchemaDoc { protocol_version: PROTOCOL_VERSION, byte_order, payload, header, element };
        // Serialising plain structs of strings and integers cannot fail.
        (name, serde_json::to_vec_pretty(&doc).unwrap_or_default())
    }
}

impl std::fmt::Display for Topic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The schema data of a channel.
#[derive(Serialize)]
struct SchemaDoc {
    protocol_version: u32,
    byte_order: &'static str,
    payload: &'static str,
    header: Layout,
    #[serde(skip_serializing_if = "Option::is_none")]
    element: Option<Layout>,
}

#[derive(Serialize)]
struct Layout {
    #[serde(rename = "type")]
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

impl Layout {
    fn of<T: ZeroCopySend>(fields: Vec<Field>) -> Self {
        // SAFETY: type_name only returns the name iceoryx2 checks; it has no precondition.
        let type_name = unsafe { <T as ZeroCopySend>::type_name() };
        Self { type_name, size: size_of::<T>(), align: align_of::<T>(), fields }
    }
}

#[derive(Serialize)]
struct Field {
    name: &'static str,
    #[serde(rename = "type")]
    type_name: String,
    offset: usize,
    unit: &'static str,
}

/// The name of a field's type in the schema.
trait FieldType {
    fn name() -> String;
}

macro_rules! scalar_field_types {
    ($($t:ty),*) => {
        $(impl FieldType for $t {
            fn name() -> String {
                stringify!($t).to_owned()
            }
        })*
    };
}
scalar_field_types!(f64, u64, u32, u8);

impl<T: FieldType, const N: usize> FieldType for [T; N] {
    fn name() -> String {
        format!("{}[{N}]", T::name())
    }
}

/// A field whose type is that of the field `_access` reads.
fn field<S, T: FieldType>(name: &'static str, offset: usize, unit: &'static str, _access: fn(&S) -> &T) -> Field {
    Field { name, type_name: T::name(), offset, unit }
}

/// The layout of struct `$t` with its fields in memory order and their units ("" when none).
macro_rules! layout {
    ($t:ty { $($f:ident: $unit:literal),* $(,)? }) => {
        Layout::of::<$t>(vec![$(field(stringify!($f), offset_of!($t, $f), $unit, |s: &$t| &s.$f)),*])
    };
}

fn disk_state_layout() -> Layout {
    layout!(DiskState { position: "m", velocity: "m/s", angular_velocity: "rad/s", radius: "m", volume: "m^2", inverse_mass: "m/kg", grain: "", contacts: "", grain_position: "m" })
}

fn disk_force_layout() -> Layout {
    layout!(DiskForce { drag: "N/m", pressure: "N/m" })
}

fn porosity_layout() -> Layout {
    Layout::of::<f64>(vec![Field { name: "porosity", type_name: f64::name(), offset: 0, unit: "" }])
}

fn particles_header_layout() -> Layout {
    layout!(ParticlesHeader { step: "", time: "s", phase: "", count: "", kinetic_energy: "J/kg", substeps: "", unconverged: "" })
}

fn forces_header_layout() -> Layout {
    layout!(ForcesHeader { step: "", time: "s", phase: "", count: "", newton_iterations: "", converged: "", residual: "", solid_volume: "m^2", min_porosity: "" })
}

fn porosity_header_layout() -> Layout {
    layout!(PorosityHeader { step: "", time: "s", count: "", reserved: "" })
}

fn command_layout() -> Layout {
    layout!(Command { protocol_version: "", kind: "", step: "", time: "s", dt: "s", flags: "", disk_count: "", alpha: "", coupler_pid: "", reserved: "" })
}

fn status_layout() -> Layout {
    layout!(Status { protocol_version: "", role: "", kind: "", pid: "", step: "", disk_count: "", node_count: "", message: "" })
}

/// A message's header, or a fixed message: what gives its topic, sequence and publish time.
trait Stamped: Pod {
    const TOPIC: Topic;
    fn step(&self) -> u64;
    /// Simulated time (s).
    fn time(&self) -> f64;
}

/// The header of a slice message.
trait SliceHeader: Stamped {
    fn count(&self) -> u32;
}

/// Seconds to whole nanoseconds; `as` saturates, so a negative or NaN time gives 0.
fn nanoseconds(time: f64) -> u64 {
    (time * 1e9).round() as u64
}

fn sequence(step: u64) -> u32 {
    u32::try_from(step).unwrap_or(u32::MAX)
}

macro_rules! stamped {
    ($($t:ty => $topic:expr),*) => {
        $(impl Stamped for $t {
            const TOPIC: Topic = $topic;
            fn step(&self) -> u64 {
                self.step
            }
            fn time(&self) -> f64 {
                self.time
            }
        })*
    };
}
stamped!(Command => Topic::Command, ParticlesHeader => Topic::Particles, ForcesHeader => Topic::Forces, PorosityHeader => Topic::Porosity);

impl Stamped for Status {
    const TOPIC: Topic = Topic::Status;
    fn step(&self) -> u64 {
        self.step
    }
    /// A status carries no simulated time: its publish_time is 0.
    fn time(&self) -> f64 {
        0.0
    }
}

macro_rules! slice_header {
    ($($t:ty),*) => {
        $(impl SliceHeader for $t {
            fn count(&self) -> u32 {
                self.count
            }
        })*
    };
}
slice_header!(ParticlesHeader, ForcesHeader, PorosityHeader);

/// Bytes of a slice message with `count` elements.
fn slice_size<H: SliceHeader, T>(count: u32) -> usize {
    size_of::<H>() + count as usize * size_of::<T>()
}

/// What the run's Metadata record holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunMetadata {
    /// The resolved scene, as TOML text.
    pub scene_toml: String,
    /// The run's name (`grainflow/<run>/` services).
    pub run: String,
    pub protocol_version: u32,
    /// Further keys (e.g. versions, command line); none may be one of the keys above.
    pub extra: BTreeMap<String, String>,
}

impl RunMetadata {
    /// Metadata of this build's protocol version, without extra keys.
    pub fn new(scene_toml: impl Into<String>, run: impl Into<String>) -> Self {
        Self { scene_toml: scene_toml.into(), run: run.into(), protocol_version: PROTOCOL_VERSION, extra: BTreeMap::new() }
    }

    fn to_record(&self, file: &Path) -> Result<mcap::records::Metadata, RecordError> {
        let mut metadata = BTreeMap::from([
            (KEY_VERSION.to_owned(), self.protocol_version.to_string()),
            (KEY_SCENE.to_owned(), self.scene_toml.clone()),
            (KEY_RUN.to_owned(), self.run.clone()),
        ]);
        for (key, value) in &self.extra {
            if metadata.insert(key.clone(), value.clone()).is_some() {
                return Err(RecordError::BadMetadata { file: file.to_owned(), key: key.clone(), detail: "an extra key may not be a reserved key".into() });
            }
        }
        Ok(mcap::records::Metadata { name: METADATA_NAME.to_owned(), metadata })
    }

    fn from_record(file: &Path, mut metadata: BTreeMap<String, String>) -> Result<Self, RecordError> {
        let bad = |key: &str, detail: String| RecordError::BadMetadata { file: file.to_owned(), key: key.to_owned(), detail };
        let mut take = |key: &str| metadata.remove(key).ok_or_else(|| bad(key, "missing".into()));
        let version = take(KEY_VERSION)?;
        let found: u32 = version.parse().map_err(|_| bad(KEY_VERSION, format!("`{version}` is not a version number")))?;
        if found != PROTOCOL_VERSION {
            return Err(RecordError::Version { file: file.to_owned(), found, expected: PROTOCOL_VERSION });
        }
        let (scene_toml, run) = (take(KEY_SCENE)?, take(KEY_RUN)?);
        Ok(Self { scene_toml, run, protocol_version: found, extra: metadata })
    }
}

/// Writes the log of a run. Dropping it without [`Recorder::finish`] still writes the messages
/// recorded so far and finishes the file (mcap's writer does on drop, ignoring errors): an early
/// error return leaves a valid file.
pub struct Recorder {
    /// `None` once finished.
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// Channel id of each topic, indexed by `Topic as usize`.
    channels: [u16; 5],
    path: PathBuf,
    /// The messages recorded since the last [`Recorder::end_step`], each with the end of its
    /// payload in `payloads`: copied, not yet compressed (see the module's "Compression").
    pending: Vec<(MessageHeader, usize)>,
    payloads: Vec<u8>,
}

/// zstd level of the chunks (see the module's "Compression").
pub const ZSTD_LEVEL: u32 = 1;

impl Recorder {
    /// Creates the file with its header, metadata, schemas and channels, already on disk.
    pub fn create(path: &Path, metadata: &RunMetadata) -> Result<Self, RecordError> {
        let record = metadata.to_record(path)?;
        let file = File::create(path).map_err(io_error(path))?;
        let options = mcap::WriteOptions::new().profile(PROFILE).compression(Some(mcap::Compression::Zstd)).compression_level(ZSTD_LEVEL).compression_threads(0).disable_seeking(true);
        let mut writer = options.create(BufWriter::new(file)).map_err(write_error(path))?;
        writer.write_metadata(&record).map_err(write_error(path))?;
        let mut channels = [0; 5];
        for topic in Topic::ALL {
            channels[topic as usize] = add_channel(&mut writer, topic).map_err(write_error(path))?;
        }
        writer.flush().map_err(write_error(path))?;
        Ok(Self { writer: Some(writer), channels, path: path.to_owned(), pending: Vec::new(), payloads: Vec::new() })
    }

    /// Stores an input file of the run (a packing, a mesh) as an attachment named `name` (the
    /// scene key that names it), so that the log alone can rerun the scene.
    pub fn attach(&mut self, name: &str, data: &[u8]) -> Result<(), RecordError> {
        let attachment = mcap::Attachment { log_time: 0, create_time: 0, name: name.to_owned(), media_type: "application/octet-stream".into(), data: data.into() };
        self.write_pending()?;
        let writer = self.writer.as_mut().expect("finish consumes the recorder");
        writer.attach(&attachment).map_err(write_error(&self.path))?;
        writer.flush().map_err(write_error(&self.path))
    }

    pub fn record_command(&mut self, command: &Command, log_time: u64) -> Result<(), RecordError> {
        self.enqueue(command, &[], log_time);
        Ok(())
    }

    pub fn record_status(&mut self, status: &Status, log_time: u64) -> Result<(), RecordError> {
        self.enqueue(status, &[], log_time);
        Ok(())
    }

    pub fn record_particles(&mut self, header: &ParticlesHeader, disks: &[DiskState], log_time: u64) -> Result<(), RecordError> {
        self.enqueue_slice(header, disks, log_time)
    }

    pub fn record_forces(&mut self, header: &ForcesHeader, forces: &[DiskForce], log_time: u64) -> Result<(), RecordError> {
        self.enqueue_slice(header, forces, log_time)
    }

    pub fn record_porosity(&mut self, header: &PorosityHeader, porosity: &[f64], log_time: u64) -> Result<(), RecordError> {
        self.enqueue_slice(header, porosity, log_time)
    }

    /// Closes the current chunk and flushes it: everything recorded so far is on disk (in the
    /// operating system's hands, not synced) as complete chunks.
    pub fn end_step(&mut self) -> Result<(), RecordError> {
        self.write_pending()?;
        self.writer.as_mut().expect("finish consumes the recorder").flush().map_err(write_error(&self.path))
    }

    /// Writes the summary and footer and syncs the file to disk.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.write_pending()?;
        let mut writer = self.writer.take().expect("finish consumes the recorder");
        writer.finish().map_err(write_error(&self.path))?;
        let file = writer.into_inner().into_inner().map_err(|e| io_error(&self.path)(e.into_error()))?;
        file.sync_all().map_err(io_error(&self.path))
    }

    /// Compresses the pending messages into the current chunk, in the order they were recorded.
    fn write_pending(&mut self) -> Result<(), RecordError> {
        let writer = self.writer.as_mut().expect("finish consumes the recorder");
        let mut start = 0;
        for (message, end) in self.pending.drain(..) {
            writer.write_to_known_channel(&message, &self.payloads[start..end]).map_err(write_error(&self.path))?;
            start = end;
        }
        self.payloads.clear();
        Ok(())
    }

    /// Refuses a slice whose length is not its header's count: the log could not be read back.
    fn enqueue_slice<H: SliceHeader, T: Pod>(&mut self, header: &H, items: &[T], log_time: u64) -> Result<(), RecordError> {
        let (expected, found) = (slice_size::<H, T>(header.count()), size_of::<H>() + size_of_val(items));
        if expected != found {
            return Err(RecordError::Size { file: self.path.clone(), topic: H::TOPIC, sequence: sequence(header.step()), expected, found });
        }
        self.enqueue(header, bytes_of(items), log_time);
        Ok(())
    }

    /// Queues a message until [`Recorder::end_step`]: a copy of its bytes.
    fn enqueue<H: Stamped>(&mut self, header: &H, items: &[u8], log_time: u64) {
        self.payloads.extend_from_slice(bytes_of(std::slice::from_ref(header)));
        self.payloads.extend_from_slice(items);
        let message = MessageHeader { channel_id: self.channels[H::TOPIC as usize], sequence: sequence(header.step()), log_time, publish_time: nanoseconds(header.time()) };
        self.pending.push((message, self.payloads.len()));
    }
}

impl Drop for Recorder {
    /// An unfinished recorder writes its pending messages (ignoring errors, as mcap's writer
    /// does when it then finishes the file).
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = self.write_pending();
        }
    }
}

fn add_channel(writer: &mut mcap::Writer<BufWriter<File>>, topic: Topic) -> mcap::McapResult<u16> {
    let (name, data) = topic.schema();
    let schema = writer.add_schema(&name, SCHEMA_ENCODING, &data)?;
    let metadata = BTreeMap::from([(KEY_VERSION.to_owned(), PROTOCOL_VERSION.to_string())]);
    writer.add_channel(schema, topic.name(), MESSAGE_ENCODING, &metadata)
}

/// A decoded message.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    Command(Command),
    Status(Status),
    Particles(ParticlesHeader, Vec<DiskState>),
    Forces(ForcesHeader, Vec<DiskForce>),
    Porosity(PorosityHeader, Vec<f64>),
}

/// A value copied out of bytes of any alignment; `None` unless they are exactly its size.
fn read_value<T: Pod>(bytes: &[u8]) -> Option<T> {
    // SAFETY: the length is T's, read_unaligned needs no alignment, and T is plain data of
    // integers and floats (Pod), for which any bit pattern is a value.
    (bytes.len() == size_of::<T>()).then(|| unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// A fixed message, or `Err((expected, found))` bytes.
fn decode_fixed<H: Stamped>(bytes: &[u8]) -> Result<H, (usize, usize)> {
    read_value(bytes).ok_or((size_of::<H>(), bytes.len()))
}

/// A slice message's header and its `count` elements, or `Err((expected, found))` bytes.
fn decode_slice<H: SliceHeader, T: Pod + Default>(bytes: &[u8]) -> Result<(H, Vec<T>), (usize, usize)> {
    let header: H = bytes.get(..size_of::<H>()).and_then(read_value).ok_or((size_of::<H>(), bytes.len()))?;
    let expected = slice_size::<H, T>(header.count());
    let items = if bytes.len() == expected { from_bytes(&bytes[size_of::<H>()..]) } else { None };
    Ok((header, items.ok_or((expected, bytes.len()))?))
}

impl Message {
    fn decode(topic: Topic, bytes: &[u8]) -> Result<Self, (usize, usize)> {
        Ok(match topic {
            Topic::Command => Message::Command(decode_fixed(bytes)?),
            Topic::Status => Message::Status(decode_fixed(bytes)?),
            Topic::Particles => {
                let (header, disks) = decode_slice(bytes)?;
                Message::Particles(header, disks)
            }
            Topic::Forces => {
                let (header, forces) = decode_slice(bytes)?;
                Message::Forces(header, forces)
            }
            Topic::Porosity => {
                let (header, porosity) = decode_slice(bytes)?;
                Message::Porosity(header, porosity)
            }
        })
    }
}

/// A recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct Logged {
    pub topic: Topic,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub message: Message,
    /// The payload as recorded, for bit-for-bit comparisons.
    pub payload: Vec<u8>,
}

/// A schema record as read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LoggedSchema {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A channel record as read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LoggedChannel {
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
    pub schema: Option<LoggedSchema>,
}

/// A log read back: checked whole when opened, its messages decoded on demand.
pub struct Log {
    path: PathBuf,
    bytes: Vec<u8>,
    metadata: RunMetadata,
    channels: HashMap<u16, LoggedChannel>,
    /// Offsets of the data section's chunks and loose messages, in file order.
    data_records: Vec<usize>,
    truncated: bool,
    attachments: Vec<(String, Vec<u8>)>,
}

impl Log {
    /// Reads and checks the file: records, chunk CRCs, the summary against the data, the run's
    /// metadata and its protocol version. A file without its footer (a run that was killed) is
    /// read up to its last complete record and reported [`Log::truncated`].
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let bytes = fs::read(path).map_err(io_error(path))?;
        if !bytes.starts_with(MAGIC) {
            return Err(RecordError::NotMcap { file: path.to_owned() });
        }
        let complete = bytes.len() >= 2 * MAGIC.len() && bytes.ends_with(MAGIC);
        let scan = Scan::run(path, &bytes, complete)?;
        if complete {
            check_summary(path, &bytes, scan.messages)?;
        }
        let metadata = scan.metadata.ok_or_else(|| RecordError::MissingMetadata { file: path.to_owned() })?;
        let metadata = RunMetadata::from_record(path, metadata)?;
        Ok(Self { path: path.to_owned(), bytes, metadata, channels: scan.channels, data_records: scan.data_records, truncated: !complete, attachments: scan.attachments })
    }

    pub fn metadata(&self) -> &RunMetadata {
        &self.metadata
    }

    /// The run's input files ([`Recorder::attach`]): (scene key, bytes), in file order.
    pub fn attachments(&self) -> &[(String, Vec<u8>)] {
        &self.attachments
    }

    /// The file has no footer: it holds the messages of its complete chunks only.
    pub fn truncated(&self) -> bool {
        self.truncated
    }

    pub fn channel(&self, topic: Topic) -> Option<&LoggedChannel> {
        self.channels.values().find(|c| c.topic == topic.name())
    }

    /// The messages in file order, decompressing one chunk at a time.
    pub fn messages(&self) -> impl Iterator<Item = Result<Logged, RecordError>> + '_ {
        self.data_records.iter().flat_map(move |&offset| self.messages_at(offset))
    }

    fn messages_at(&self, offset: usize) -> Vec<Result<Logged, RecordError>> {
        let records = record_at(&self.bytes, offset)
            .ok_or_else(|| corrupt(&self.path, offset, None, "record runs past the end of the file".into()))
            .and_then(|record| records_in(&self.path, offset, record));
        match records {
            Err(e) => vec![Err(e)],
            Ok(records) => records
                .into_iter()
                .filter_map(|record| match record {
                    Record::Message { header, data } => Some(self.decode(header, data.into_owned())),
                    _ => None,
                })
                .collect(),
        }
    }

    fn decode(&self, header: MessageHeader, payload: Vec<u8>) -> Result<Logged, RecordError> {
        let channel = self.channels.get(&header.channel_id);
        let topic = channel.filter(|c| c.message_encoding == MESSAGE_ENCODING).and_then(|c| Topic::from_name(&c.topic));
        let Some(topic) = topic else {
            let channel = channel.map_or(format!("{} (undefined)", header.channel_id), |c| format!("`{}` (encoding `{}`)", c.topic, c.message_encoding));
            return Err(RecordError::Channel { file: self.path.clone(), sequence: header.sequence, channel });
        };
        let message = Message::decode(topic, &payload)
            .map_err(|(expected, found)| RecordError::Size { file: self.path.clone(), topic, sequence: header.sequence, expected, found })?;
        Ok(Logged { topic, sequence: header.sequence, log_time: header.log_time, publish_time: header.publish_time, message, payload })
    }
}

/// The top-level record (opcode, length, body) at `offset`, if the file holds all of it.
fn record_at(bytes: &[u8], offset: usize) -> Option<&[u8]> {
    let prefix = bytes.get(offset..offset.checked_add(9)?)?;
    let length = usize::try_from(u64::from_le_bytes(prefix[1..9].try_into().ok()?)).ok()?;
    bytes.get(offset..offset.checked_add(9)?.checked_add(length)?)
}

/// The records of one top-level record: a chunk's content (its CRC checked before any is
/// returned), or the record itself.
fn records_in(file: &Path, offset: usize, record: &[u8]) -> Result<Vec<Record<'static>>, RecordError> {
    let fail = |e: McapError| corrupt(file, offset, record.first().copied(), describe(&e));
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(READ_LIMIT);
    let mut reader = LinearReader::new_with_options(options);
    let (mut input, mut records) = (record, Vec::new());
    while let Some(event) = reader.next_event() {
        match event.map_err(fail)? {
            LinearReadEvent::ReadRequest(want) => {
                let n = want.min(input.len());
                reader.insert(n).copy_from_slice(&input[..n]);
                reader.notify_read(n);
                input = &input[n..];
            }
            LinearReadEvent::Record { data, opcode } => records.push(mcap::parse_record(opcode, data).map_err(fail)?.into_owned()),
        }
    }
    Ok(records)
}

/// What a pass over the data section found.
#[derive(Default)]
struct Scan {
    metadata: Option<BTreeMap<String, String>>,
    schemas: HashMap<u16, LoggedSchema>,
    channels: HashMap<u16, LoggedChannel>,
    data_records: Vec<usize>,
    messages: u64,
    attachments: Vec<(String, Vec<u8>)>,
}

impl Scan {
    /// Reads every record of the data section. Without the footer (`complete` false) it ends at
    /// the first incomplete record; with it, an incomplete record is corruption.
    fn run(file: &Path, bytes: &[u8], complete: bool) -> Result<Self, RecordError> {
        let mut scan = Scan::default();
        let mut offset = MAGIC.len();
        while let Some(record) = record_at(bytes, offset) {
            match record[0] {
                op::DATA_END => return Ok(scan),
                op::CHUNK | op::MESSAGE => scan.data_records.push(offset),
                _ => {}
            }
            for inner in records_in(file, offset, record)? {
                scan.visit(file, offset, inner)?;
            }
            offset += record.len();
        }
        match complete {
            true => Err(corrupt(file, offset, bytes.get(offset).copied(), "record runs past the end of the file".into())),
            false => Ok(scan),
        }
    }

    fn visit(&mut self, file: &Path, offset: usize, record: Record<'static>) -> Result<(), RecordError> {
        match record {
            Record::Schema { header, data } => {
                self.schemas.insert(header.id, LoggedSchema { name: header.name, encoding: header.encoding, data: data.into_owned() });
            }
            Record::Channel(c) => {
                let schema = match c.schema_id {
                    0 => None,
                    id => Some(self.schemas.get(&id).cloned().ok_or_else(|| corrupt(file, offset, Some(op::CHANNEL), format!("channel `{}` refers to unknown schema {id}", c.topic)))?),
                };
                self.channels.insert(c.id, LoggedChannel { topic: c.topic, message_encoding: c.message_encoding, metadata: c.metadata, schema });
            }
            Record::Message { header, .. } => {
                if !self.channels.contains_key(&header.channel_id) {
                    return Err(corrupt(file, offset, Some(op::MESSAGE), format!("message {} refers to unknown channel {}", header.sequence, header.channel_id)));
                }
                self.messages += 1;
            }
            Record::Metadata(m) if m.name == METADATA_NAME => self.metadata = Some(m.metadata),
            Record::Attachment { header, data, .. } => self.attachments.push((header.name, data.into_owned())),
            _ => {}
        }
        Ok(())
    }
}

/// The summary, read by the mcap crate, must be there and count the messages of the data section.
fn check_summary(file: &Path, bytes: &[u8], messages: u64) -> Result<(), RecordError> {
    let fail = |detail: String| RecordError::Summary { file: file.to_owned(), detail };
    let summary = mcap::Summary::read(bytes).map_err(|e| fail(describe(&e)))?.ok_or_else(|| fail("missing".into()))?;
    match summary.stats.map(|s| s.message_count) {
        Some(counted) if counted == messages => Ok(()),
        Some(counted) => Err(fail(format!("its statistics count {counted} messages, the data section holds {messages}"))),
        None => Err(fail("no statistics record".into())),
    }
}
