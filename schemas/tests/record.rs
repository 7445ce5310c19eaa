//! The MCAP log of a run: written by `Recorder`, read back by `Log` and by the standard Python
//! `mcap` reader; damaged files give errors, never panics.

use schemas::protocol::*;
use schemas::record::{Log, Logged, Message, RecordError, Recorder, RunMetadata, Topic};
use std::collections::BTreeMap;
use std::fs;
use std::mem::{offset_of, size_of};
use std::path::{Path, PathBuf};

/// Folder `record/test` under cargo's temporary directory, emptied.
fn scratch(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("record").join(test);
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn metadata() -> RunMetadata {
    let mut metadata = RunMetadata::new("[fluid]\nviscosity = 1e-3\n", "run-7");
    metadata.extra.insert("solver".into(), "granular 0.1".into());
    metadata
}

/// The five messages of step `n`, every value distinct.
fn step_messages(n: u64) -> Vec<Message> {
    let t = n as f64 * 1e-3;
    let disks = (0..3)
        .map(|i| {
            let x = n as f64 + i as f64 / 10.0;
            DiskState { position: [x, -x], velocity: [x + 0.01, x + 0.02], angular_velocity: x + 0.03, radius: 1e-3 + x, volume: 2e-6 * x, inverse_mass: 4.0 + x, grain: i, contacts: 2 * i, grain_position: [x + 0.5, x - 0.5] }
        })
        .collect::<Vec<_>>();
    let forces = (0..3).map(|i| DiskForce { drag: [n as f64 - i as f64, 1.5], pressure: [0.25 * i as f64, -(n as f64)] }).collect::<Vec<_>>();
    let porosity = (0..4).map(|i| 0.4 + 0.01 * i as f64 + n as f64 * 1e-4).collect::<Vec<_>>();
    let command = Command { protocol_version: PROTOCOL_VERSION, kind: COMMAND_STEP, step: n, time: t, dt: 1e-3, flags: FLAG_FLUID, disk_count: 3, alpha: 0.5, coupler_pid: 42, reserved: 0 };
    let status = Status { step: n, node_count: 4, ..Status::new(Role::Fluid, STATUS_READY, n, &format!("step {n} done")) };
    vec![
        Message::Command(command),
        Message::Particles(ParticlesHeader { step: n, time: t, phase: PHASE_FINAL, count: 3, kinetic_energy: 0.1 * n as f64, substeps: 4, unconverged: 1 }, disks),
        Message::Porosity(PorosityHeader { step: n, time: t, count: 4, reserved: 0 }, porosity),
        Message::Forces(ForcesHeader { step: n, time: t, phase: PHASE_FINAL, count: 3, newton_iterations: 5, converged: 1, residual: 1e-9, solid_volume: 3e-6, min_porosity: 0.4 }, forces),
        Message::Status(status),
    ]
}

/// Records `message` and returns what the log must give back for it.
fn record(recorder: &mut Recorder, message: Message, log_time: u64) -> Logged {
    let one = |bytes: &[u8]| bytes.to_vec();
    let (topic, step, time, payload) = match &message {
        Message::Command(c) => {
            recorder.record_command(c, log_time).unwrap();
            (Topic::Command, c.step, c.time, one(bytes_of(&[*c])))
        }
        Message::Status(s) => {
            recorder.record_status(s, log_time).unwrap();
            (Topic::Status, s.step, 0.0, one(bytes_of(&[*s])))
        }
        Message::Particles(h, d) => {
            recorder.record_particles(h, d, log_time).unwrap();
            (Topic::Particles, h.step, h.time, [bytes_of(&[*h]), bytes_of(d)].concat())
        }
        Message::Forces(h, f) => {
            recorder.record_forces(h, f, log_time).unwrap();
            (Topic::Forces, h.step, h.time, [bytes_of(&[*h]), bytes_of(f)].concat())
        }
        Message::Porosity(h, p) => {
            recorder.record_porosity(h, p, log_time).unwrap();
            (Topic::Porosity, h.step, h.time, [bytes_of(&[*h]), bytes_of(p)].concat())
        }
    };
    Logged { topic, sequence: step as u32, log_time, publish_time: (time * 1e9).round() as u64, message, payload }
}

/// Records `steps` steps, closing each with end_step; returns the expected messages and the file's
/// length and message count after each end_step.
fn record_steps(recorder: &mut Recorder, path: &Path, steps: u64) -> (Vec<Logged>, Vec<(u64, usize)>) {
    let (mut expected, mut flushed) = (Vec::new(), Vec::new());
    for n in 0..steps {
        for (k, message) in step_messages(n).into_iter().enumerate() {
            expected.push(record(recorder, message, 1_700_000_000_000_000_000 + n * 1_000 + k as u64));
        }
        recorder.end_step().unwrap();
        flushed.push((fs::metadata(path).unwrap().len(), expected.len()));
    }
    (expected, flushed)
}

fn read_all(log: &Log) -> Vec<Logged> {
    log.messages().collect::<Result<Vec<_>, _>>().unwrap()
}

/// A finished log of `steps` steps.
fn finished_log(path: &Path, steps: u64) -> (Vec<Logged>, Vec<(u64, usize)>) {
    let mut recorder = Recorder::create(path, &metadata()).unwrap();
    let recorded = record_steps(&mut recorder, path, steps);
    recorder.finish().unwrap();
    recorded
}

/// The offsets of each type's fields, from the structs.
fn offsets(type_name: &str) -> Vec<(&'static str, usize)> {
    macro_rules! of {
        ($t:ty: $($f:ident),*) => { vec![$((stringify!($f), offset_of!($t, $f))),*] };
    }
    match type_name {
        "grainflow::DiskState" => of!(DiskState: position, velocity, angular_velocity, radius, volume, inverse_mass, grain, contacts, grain_position),
        "grainflow::DiskForce" => of!(DiskForce: drag, pressure),
        "grainflow::ParticlesHeader" => of!(ParticlesHeader: step, time, phase, count, kinetic_energy, substeps, unconverged),
        "grainflow::ForcesHeader" => of!(ForcesHeader: step, time, phase, count, newton_iterations, converged, residual, solid_volume, min_porosity),
        "grainflow::PorosityHeader" => of!(PorosityHeader: step, time, count, reserved),
        "grainflow::Command" => of!(Command: protocol_version, kind, step, time, dt, flags, disk_count, alpha, coupler_pid, reserved),
        "grainflow::Status" => of!(Status: protocol_version, role, kind, pid, step, disk_count, node_count, message),
        "f64" => vec![("porosity", 0)],
        other => panic!("unexpected type {other}"),
    }
}

/// Bytes of a schema field type: "f64", "u32", "f64[2]", "u8[232]".
fn type_size(ty: &str) -> usize {
    let (scalar, count) = match ty.split_once('[') {
        Some((scalar, rest)) => (scalar, rest.trim_end_matches(']').parse::<usize>().unwrap()),
        None => (ty, 1),
    };
    count * match scalar {
        "f64" | "u64" => 8,
        "u32" => 4,
        "u8" => 1,
        other => panic!("unexpected scalar type {other}"),
    }
}

/// A layout of the schema JSON has the struct's size and alignment, its fields at the offsets of
/// the struct, and fields that tile it exactly (no field is missing).
fn check_layout(layout: &serde_json::Value, size: usize) {
    let type_name = layout["type"].as_str().unwrap();
    assert_eq!(layout["size"].as_u64().unwrap() as usize, size, "{type_name}");
    assert_eq!(layout["align"].as_u64().unwrap(), 8, "{type_name}");
    let fields = layout["fields"].as_array().unwrap();
    let listed: Vec<(&str, usize)> = fields.iter().map(|f| (f["name"].as_str().unwrap(), f["offset"].as_u64().unwrap() as usize)).collect();
    assert_eq!(listed, offsets(type_name), "{type_name}");
    let mut end = 0;
    for f in fields {
        assert_eq!(f["offset"].as_u64().unwrap() as usize, end, "{type_name}.{}", f["name"]);
        assert!(f["unit"].is_string());
        end += type_size(f["type"].as_str().unwrap());
    }
    assert_eq!(end, size, "{type_name}: the fields do not cover the struct");
}

#[test]
fn a_finished_log_reads_back_its_metadata_messages_bytes_and_layouts() {
    let path = scratch("round-trip").join("run.mcap");
    let (expected, _) = finished_log(&path, 3);
    let log = Log::open(&path).unwrap();
    assert!(!log.truncated());
    assert_eq!(log.metadata(), &metadata());
    let logged = read_all(&log);
    assert_eq!(logged.len(), 15);
    assert_eq!(logged, expected);
    assert!(logged.iter().map(|m| m.payload.as_slice()).eq(expected.iter().map(|m| m.payload.as_slice())));

    let sizes = [
        (Topic::Command, "grainflow::Command", size_of::<Command>(), None),
        (Topic::Status, "grainflow::Status", size_of::<Status>(), None),
        (Topic::Particles, "grainflow::ParticlesHeader+[grainflow::DiskState]", size_of::<ParticlesHeader>(), Some(size_of::<DiskState>())),
        (Topic::Forces, "grainflow::ForcesHeader+[grainflow::DiskForce]", size_of::<ForcesHeader>(), Some(size_of::<DiskForce>())),
        (Topic::Porosity, "grainflow::PorosityHeader+[f64]", size_of::<PorosityHeader>(), Some(size_of::<f64>())),
    ];
    for (topic, schema_name, header_size, element_size) in sizes {
        let channel = log.channel(topic).unwrap();
        assert_eq!(channel.message_encoding, "grainflow-repr-c");
        assert_eq!(channel.metadata["protocol_version"], PROTOCOL_VERSION.to_string());
        let schema = channel.schema.as_ref().unwrap();
        assert_eq!((schema.name.as_str(), schema.encoding.as_str()), (schema_name, "grainflow-layout-json"));
        let json: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(json["protocol_version"], PROTOCOL_VERSION);
        check_layout(&json["header"], header_size);
        match element_size {
            Some(size) => check_layout(&json["element"], size),
            None => assert!(json.get("element").is_none()),
        }
    }

    // The same file through the mcap crate alone: profile, and the run's metadata record.
    let bytes = fs::read(&path).unwrap();
    let header = mcap::read::LinearReader::new(&bytes).unwrap().next().unwrap().unwrap();
    assert!(matches!(header, mcap::records::Record::Header(h) if h.profile == "grainflow"));
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let index = summary.metadata_indexes.iter().find(|m| m.name == "grainflow").unwrap();
    let record = mcap::read::metadata(&bytes, index).unwrap();
    let expected_keys = BTreeMap::from([
        ("protocol_version".to_string(), PROTOCOL_VERSION.to_string()),
        ("scene".to_string(), metadata().scene_toml),
        ("run".to_string(), "run-7".to_string()),
        ("solver".to_string(), "granular 0.1".to_string()),
    ]);
    assert_eq!(record.metadata, expected_keys);
    assert_eq!(summary.stats.unwrap().message_count, 15);
}

#[test]
fn a_recorder_dropped_without_finish_leaves_a_complete_file() {
    let path = scratch("dropped").join("run.mcap");
    let mut expected = Vec::new();
    let run = |expected: &mut Vec<Logged>| -> Result<(), String> {
        let mut recorder = Recorder::create(&path, &metadata()).map_err(|e| e.to_string())?;
        expected.extend(record_steps(&mut recorder, &path, 2).0);
        // Half of step 2 is recorded, then the step fails: the recorder is dropped, unfinished.
        for message in step_messages(2).into_iter().take(2) {
            expected.push(record(&mut recorder, message, 99));
        }
        Err("the fluid failed".into())
    };
    assert!(run(&mut expected).is_err());
    let log = Log::open(&path).unwrap();
    assert!(!log.truncated());
    assert_eq!(read_all(&log), expected);
    assert_eq!(expected.len(), 12);
}

#[test]
fn a_truncated_file_gives_the_messages_of_its_complete_chunks() {
    let dir = scratch("truncated");
    let path = dir.join("run.mcap");
    let (expected, flushed) = finished_log(&path, 4);
    let bytes = fs::read(&path).unwrap();
    let mut cuts: Vec<u64> = vec![flushed[0].0, flushed[0].0 + 1, bytes.len() as u64 - 1, bytes.len() as u64 - 30, flushed[3].0 + 5];
    for pair in flushed.windows(2) {
        let (a, b) = (pair[0].0, pair[1].0);
        cuts.extend([a + 3, (a + b) / 2, b - 9, b - 1]);
    }
    for cut in cuts {
        let cut_path = dir.join(format!("cut-{cut}.mcap"));
        fs::write(&cut_path, &bytes[..cut as usize]).unwrap();
        let log = Log::open(&cut_path).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        assert!(log.truncated(), "cut at {cut}");
        assert_eq!(log.metadata(), &metadata());
        let logged = read_all(&log);
        // Every step flushed before the cut is there; a step whose chunk is complete but whose
        // message indexes were cut is there too.
        let at_least = flushed.iter().filter(|(len, _)| *len <= cut).map(|(_, n)| *n).max().unwrap();
        let at_most = flushed.iter().find(|(len, _)| *len > cut).map_or(expected.len(), |(_, n)| *n);
        assert!((at_least..=at_most).contains(&logged.len()), "cut at {cut}: {} messages, expected {at_least}..={at_most}", logged.len());
        assert_eq!(logged, expected[..logged.len()], "cut at {cut}");
    }
}

#[test]
fn flipped_bytes_inside_a_chunk_give_an_error_naming_the_file() {
    let dir = scratch("flipped");
    let path = dir.join("run.mcap");
    finished_log(&path, 3);
    let bytes = fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunks: Vec<_> = summary.chunk_indexes.iter().filter(|c| !c.message_index_offsets.is_empty()).collect();
    assert_eq!(chunks.len(), 3);
    for (i, chunk) in chunks.into_iter().enumerate() {
        for at in [chunk.chunk_length / 2, chunk.chunk_length - 8] {
            assert!(at > 80, "the flipped byte must be in the chunk's compressed data");
            let mut damaged = bytes.clone();
            let offset = (chunk.chunk_start_offset + at) as usize;
            damaged[offset] ^= 0x5a;
            let damaged_path = dir.join(format!("damaged-{i}-{at}.mcap"));
            fs::write(&damaged_path, &damaged).unwrap();
            let error = Log::open(&damaged_path).err().unwrap_or_else(|| panic!("byte {offset} flipped but the file opens"));
            assert!(matches!(error, RecordError::Corrupt { .. }), "{error}");
            let text = error.to_string();
            assert!(text.contains(&format!("damaged-{i}-{at}.mcap")), "{text}");
            assert!(text.contains(&format!("chunk at byte {}", chunk.chunk_start_offset)), "{text}");
        }
    }
}

#[test]
fn a_log_of_another_protocol_version_is_refused_naming_both_versions() {
    let path = scratch("version").join("run.mcap");
    let old = RunMetadata { protocol_version: 999, ..metadata() };
    let mut recorder = Recorder::create(&path, &old).unwrap();
    record_steps(&mut recorder, &path, 1);
    recorder.finish().unwrap();
    let error = Log::open(&path).err().unwrap();
    assert!(matches!(error, RecordError::Version { found: 999, expected: PROTOCOL_VERSION, .. }), "{error}");
    let text = error.to_string();
    assert!(text.contains("999") && text.contains(&format!("version {PROTOCOL_VERSION}")) && text.contains("run.mcap"), "{text}");
}

/// A file written with the mcap crate directly: the run's metadata, a `forces` and a `command`
/// channel, and one message each of the given payloads.
fn hand_written(path: &Path, forces: &[u8], command: &[u8]) {
    let mut writer = mcap::Writer::new(fs::File::create(path).unwrap()).unwrap();
    let keys = [("protocol_version", PROTOCOL_VERSION.to_string()), ("scene", String::new()), ("run", "r".into())];
    let metadata = keys.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    writer.write_metadata(&mcap::records::Metadata { name: "grainflow".into(), metadata }).unwrap();
    for (sequence, topic, payload) in [(4, "forces", forces), (5, "command", command)] {
        let channel = writer.add_channel(0, topic, "grainflow-repr-c", &BTreeMap::new()).unwrap();
        let header = mcap::records::MessageHeader { channel_id: channel, sequence, log_time: 1, publish_time: 2 };
        writer.write_to_known_channel(&header, payload).unwrap();
    }
    writer.finish().unwrap();
}

#[test]
fn a_payload_of_the_wrong_size_gives_the_size_error_naming_the_topic() {
    let path = scratch("size").join("run.mcap");
    let header = ForcesHeader { step: 4, count: 3, ..Default::default() };
    let two_forces = [bytes_of(&[header]), bytes_of(&[DiskForce::default(); 2])].concat();
    let command = Command { step: 5, ..Default::default() };
    hand_written(&path, &two_forces, &bytes_of(&[command])[..55]);
    let log = Log::open(&path).unwrap();
    let results: Vec<_> = log.messages().collect();
    assert_eq!(results.len(), 2);
    let expected = (size_of::<ForcesHeader>() + 3 * size_of::<DiskForce>(), size_of::<ForcesHeader>() + 2 * size_of::<DiskForce>());
    match &results[0] {
        Err(e @ RecordError::Size { topic: Topic::Forces, sequence: 4, expected: x, found: f, .. }) => {
            assert_eq!((*x, *f), expected);
            let text = e.to_string();
            assert!(text.contains("forces message 4") && text.contains(&expected.0.to_string()) && text.contains(&expected.1.to_string()), "{text}");
        }
        other => panic!("expected the size error of forces, got {other:?}"),
    }
    match &results[1] {
        Err(RecordError::Size { topic: Topic::Command, sequence: 5, expected: 56, found: 55, .. }) => {}
        other => panic!("expected the size error of command, got {other:?}"),
    }
}

#[test]
fn recording_a_slice_whose_length_is_not_its_count_is_refused() {
    let path = scratch("count").join("run.mcap");
    let mut recorder = Recorder::create(&path, &metadata()).unwrap();
    let header = PorosityHeader { step: 2, count: 5, ..Default::default() };
    let error = recorder.record_porosity(&header, &[0.5; 4], 0).err().unwrap();
    assert!(matches!(error, RecordError::Size { topic: Topic::Porosity, sequence: 2, expected: 64, found: 56, .. }), "{error}");
    recorder.finish().unwrap();
    assert_eq!(Log::open(&path).unwrap().messages().count(), 0);
}

/// The standard Python reader (`python3 -m pip install mcap`) reads a finished file and one whose
/// recorder was dropped unfinished, through their summaries, and finds every message on its topic.
#[test]
fn the_python_mcap_reader_reads_every_message() {
    let has_mcap = std::process::Command::new("python3").args(["-c", "import mcap.reader"]).output().is_ok_and(|o| o.status.success());
    if !has_mcap {
        if std::env::var("GRAINFLOW_SKIP_PYMCAP").as_deref() == Ok("1") {
            eprintln!("skipped: the Python mcap package is missing and GRAINFLOW_SKIP_PYMCAP=1");
            return;
        }
        panic!("the Python mcap package is missing: python3 -m pip install mcap (or set GRAINFLOW_SKIP_PYMCAP=1 to skip)");
    }
    let dir = scratch("python");
    finished_log(&dir.join("finished.mcap"), 3);
    let mut recorder = Recorder::create(&dir.join("dropped.mcap"), &metadata()).unwrap();
    record_steps(&mut recorder, &dir.join("dropped.mcap"), 3);
    drop(recorder);
    let script = "import sys, collections
from mcap.reader import make_reader
with open(sys.argv[1], 'rb') as f:
    reader = make_reader(f)
    counts = collections.Counter(channel.topic for _, channel, _ in reader.iter_messages())
    meta = {m.name: m.metadata for m in reader.iter_metadata()}
    profile = reader.get_header().profile
print(profile, meta['grainflow']['run'], sorted(counts.items()))";
    for file in ["finished.mcap", "dropped.mcap"] {
        let output = std::process::Command::new("python3").args(["-c", script]).arg(dir.join(file)).output().unwrap();
        assert!(output.status.success(), "{file}: {}", String::from_utf8_lossy(&output.stderr));
        let text = String::from_utf8(output.stdout).unwrap();
        assert_eq!(text.trim(), "grainflow run-7 [('command', 3), ('forces', 3), ('particles', 3), ('porosity', 3), ('status', 3)]", "{file}");
    }
}
