//! Shared helpers of the cross-process integration tests: locate the built binaries, run them
//! with a time limit, and give each test a scratch folder of its own.
//!
//! The binaries are not built by `cargo test -p integration`: build them first with
//! `cargo build --release --workspace --bins` (or without `--release` for debug tests).

use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Longest a single run of a binary may take before the test is failed (the test scenes take a
/// fraction of a second in release mode; this only guards against a hung process).
pub const RUN_TIME_LIMIT: Duration = Duration::from_secs(120);

/// `target/<profile>`: the test executable is `target/<profile>/deps/<test>-<hash>`.
pub fn target_profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable has a path");
    let deps = exe.parent().expect("the test executable lies in target/<profile>/deps");
    deps.parent().expect("target/<profile>/deps has a parent").to_path_buf()
}

/// Path of the workspace binary `name` next to the test executable's profile; panics with a
/// hint to build it when it is missing.
pub fn binary(name: &str) -> PathBuf {
    let path = target_profile_dir().join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.is_file(),
        "the `{name}` binary is missing at {}: run `cargo build --release --workspace --bins` first \
         (or `cargo build --workspace --bins` for tests run without --release)",
        path.display()
    );
    path
}

/// The `granular` binary.
pub fn granular_bin() -> PathBuf {
    binary("granular")
}

/// The workspace's `examples/` folder.
pub fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// examples/settling_disk.toml (and its packing) in `dir`, with `max_time` simulated seconds.
pub fn settling_scene(dir: &TempDir, max_time: f64) -> PathBuf {
    let packing = std::fs::read_to_string(examples().join("settling_disk_packing.json")).unwrap();
    dir.write("settling_disk_packing.json", &packing);
    let text = std::fs::read_to_string(examples().join("settling_disk.toml")).unwrap();
    let text = replace_once(&text, "max_time = 0.5", &format!("max_time = {max_time}"));
    dir.write("settling_disk.toml", &text)
}

/// Folder of the test scenes (`tests/scenes`).
pub fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

/// Path of the test scene `name` (e.g. `"tiny_column.toml"`).
pub fn scene_path(name: &str) -> PathBuf {
    let path = scenes_dir().join(name);
    assert!(path.is_file(), "missing test scene {}", path.display());
    path
}

/// Text of the test scene `name`.
pub fn scene_text(name: &str) -> String {
    let path = scene_path(name);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// `text` with the single occurrence of `from` replaced by `to`; panics if `from` does not occur
/// exactly once (so that a scene edit cannot silently turn a test into a no-op).
pub fn replace_once(text: &str, from: &str, to: &str) -> String {
    let n = text.matches(from).count();
    assert_eq!(n, 1, "expected exactly one `{from}` in the scene text, found {n}:\n{text}");
    text.replacen(from, to, 1)
}

/// A scratch folder under the system temporary folder with a unique name, removed (with its
/// contents) when dropped. Set `GRAINFLOW_KEEP_TEMP=1` to keep it for inspection.
#[derive(Debug)]
pub struct TempDir {
    path: PathBuf,
}

impl TempDir {
    /// Creates `<tmp>/grainflow-<label>-<pid>-<nanos>-<counter>`.
    pub fn new(label: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let label: String = label.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
        let path = std::env::temp_dir().join(format!("grainflow-{label}-{}-{nanos}-{n}", std::process::id()));
        std::fs::create_dir_all(&path).unwrap_or_else(|e| panic!("cannot create {}: {e}", path.display()));
        Self { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `self.path().join(rel)`.
    pub fn join(&self, rel: impl AsRef<Path>) -> PathBuf {
        self.path.join(rel)
    }

    /// Writes `text` to `rel` inside the folder (creating parent folders) and returns its path.
    pub fn write(&self, rel: impl AsRef<Path>, text: &str) -> PathBuf {
        let path = self.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).unwrap_or_else(|e| panic!("cannot create {}: {e}", parent.display()));
        }
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
        path
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::env::var_os("GRAINFLOW_KEEP_TEMP").is_some() {
            eprintln!("keeping {}", self.path.display());
            return;
        }
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// What a finished process reported.
#[derive(Debug)]
pub struct RunOutput {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
    pub elapsed: Duration,
}

impl RunOutput {
    /// Panics, showing both streams, unless the process exited with code 0.
    pub fn assert_success(&self) -> &Self {
        assert!(self.status.success(), "expected success, got {}\n--- stdout\n{}\n--- stderr\n{}", self.status, self.stdout, self.stderr);
        self
    }

    /// Panics unless the process exited normally with a non-zero code and without a panic.
    pub fn assert_failure(&self) -> &Self {
        assert!(
            !self.status.success() && self.status.code().is_some(),
            "expected a non-zero exit code, got {}\n--- stdout\n{}\n--- stderr\n{}",
            self.status,
            self.stdout,
            self.stderr
        );
        self.assert_no_panic()
    }

    /// Panics if stderr reports a Rust panic.
    pub fn assert_no_panic(&self) -> &Self {
        assert!(!self.stderr.contains("panicked"), "the process panicked:\n{}", self.stderr);
        self
    }

    /// Panics unless stderr contains every one of `needles`.
    pub fn assert_stderr_contains(&self, needles: &[&str]) -> &Self {
        for needle in needles {
            assert!(self.stderr.contains(needle), "stderr does not contain `{needle}`:\n{}", self.stderr);
        }
        self
    }
}

/// Runs `program` with `args` in `cwd` (the current folder if `None`), capturing both streams,
/// and fails the test if it runs longer than [`RUN_TIME_LIMIT`].
pub fn run_command<I, S>(program: &Path, args: I, cwd: Option<&Path>) -> RunOutput
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    run_command_within(program, args, cwd, RUN_TIME_LIMIT)
}

/// [`run_command`] with the time limit `limit` (long validations).
pub fn run_command_within<I, S>(program: &Path, args: I, cwd: Option<&Path>, limit: Duration) -> RunOutput
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let mut command = Command::new(program);
    command.args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    if let Some(dir) = cwd {
        command.current_dir(dir);
    }
    let start = Instant::now();
    let mut child = command.spawn().unwrap_or_else(|e| panic!("cannot start {}: {e}", program.display()));
    let reader = |mut stream: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            let _ = stream.read_to_end(&mut bytes);
            String::from_utf8_lossy(&bytes).into_owned()
        })
    };
    let stdout = reader(Box::new(child.stdout.take().expect("piped stdout")));
    let stderr = reader(Box::new(child.stderr.take().expect("piped stderr")));
    let status = loop {
        if let Some(status) = child.try_wait().expect("can wait on the child") {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{} did not finish within {limit:?}", program.display());
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let elapsed = start.elapsed();
    RunOutput { status, stdout: stdout.join().expect("stdout reader"), stderr: stderr.join().expect("stderr reader"), elapsed }
}

/// `granular run SCENE [--out OUT] --quiet`, run in `cwd` (or the current folder).
pub fn granular_run(scene: &Path, out: Option<&Path>, cwd: Option<&Path>) -> RunOutput {
    let mut args: Vec<&OsStr> = vec![OsStr::new("run"), scene.as_os_str()];
    if let Some(out) = out {
        args.push(OsStr::new("--out"));
        args.push(out.as_os_str());
    }
    args.push(OsStr::new("--quiet"));
    let output = run_command(&granular_bin(), args, cwd);
    eprintln!("granular run {} took {:.3} s", scene.display(), output.elapsed.as_secs_f64());
    output
}

/// Files directly inside `dir`, sorted by name.
pub fn list_files(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|entry| entry.expect("a folder entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Contents of `path`, failing the test with the path if it cannot be read.
pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

/// Text of `tests/scenes/tiny_column.toml`, the tiny dry column every run test starts from.
pub fn tiny_column_text() -> String {
    scene_text("tiny_column.toml")
}

/// The tiny column scene with its `[column]` section (the last one) cut off: the box, materials
/// and time settings alone, to be completed with a `[packing]` section.
pub fn tiny_scene_without_column() -> String {
    let text = tiny_column_text();
    let at = text.find("\n[column]").expect("tiny_column.toml has a [column] section");
    assert!(!text[..at].contains("[packing]"), "tiny_column.toml must not have a [packing] section");
    text[..at + 1].to_string()
}

/// The tiny scene reading its grains from the packing file `file` (as written in the scene:
/// relative to the scene file, or absolute).
pub fn tiny_packing_scene(file: &str) -> String {
    format!("{}\n[packing]\nfile = {}\n", tiny_scene_without_column(), toml_string(file))
}

/// `s` as a TOML basic string.
pub fn toml_string(s: &str) -> String {
    let mut quoted = String::from('"');
    for c in s.chars() {
        match c {
            '"' => quoted.push_str("\\\""),
            '\\' => quoted.push_str("\\\\"),
            c if c.is_control() => quoted.push_str(&format!("\\u{:04X}", c as u32)),
            c => quoted.push(c),
        }
    }
    quoted.push('"');
    quoted
}
