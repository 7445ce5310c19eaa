//! File formats shared by the Grainflow processes: atomic writes, ParaView time series and their
//! collections (`.pvd`), and TOML scene sections parsed with the key path of the first error.

use serde::de::DeserializeOwned;
use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through `path.tmp`, flushed to disk and then renamed into place, so
/// that a reader (or a run that dies) never sees a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let mut file = File::create(&tmp)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    drop(file);
    fs::rename(&tmp, path)
}

/// A ParaView collection (`.pvd`) listing `(time, file)` frames.
pub fn pvd_collection<'a>(frames: impl IntoIterator<Item = (f64, &'a str)>) -> String {
    let mut pvd = String::from("<?xml version=\"1.0\"?>\n");
    pvd.push_str("<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n<Collection>\n");
    for (t, file) in frames {
        pvd.push_str(&format!("<DataSet timestep=\"{t}\" group=\"\" part=\"0\" file=\"{file}\"/>\n"));
    }
    pvd.push_str("</Collection>\n</VTKFile>\n");
    pvd
}

/// A file or folder that could not be written, and what the system reported.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}: {source}", path.display())]
pub struct WriteError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

/// A ParaView time series in a run's folder `vtk/`: the times of the frames written so far and
/// the collections `NAME.pvd`, each listing its frame files `NAME_NNNNNN.EXT`. The collections
/// are rewritten after every frame, so that a run cut short still leaves valid ones.
#[derive(Debug)]
pub struct PvdSeries {
    dir: PathBuf,
    extension: &'static str,
    times: Vec<f64>,
}

impl PvdSeries {
    /// Creates `root/vtk` (and its parents) for a series of `.EXT` frames, none written yet.
    pub fn create(root: &Path, extension: &'static str) -> Result<Self, WriteError> {
        let dir = root.join("vtk");
        fs::create_dir_all(&dir).map_err(|source| WriteError { path: dir.clone(), source })?;
        Ok(Self { dir, extension, times: Vec::new() })
    }

    /// The folder `vtk/`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Number of frames written so far.
    pub fn frames(&self) -> usize {
        self.times.len()
    }

    /// Time of the last frame written.
    pub fn last_time(&self) -> Option<f64> {
        self.times.last().copied()
    }

    /// Path of the file of collection `name` in the next frame (number [`frames`](Self::frames)).
    pub fn next_file(&self, name: &str) -> PathBuf {
        self.dir.join(self.frame_file(name, self.frames()))
    }

    /// Counts the next frame, its files written, at `time`, and rewrites the collections of
    /// `names` so that they list it.
    pub fn add_frame(&mut self, time: f64, names: &[&str]) -> Result<(), WriteError> {
        self.times.push(time);
        for name in names {
            let files: Vec<String> = (0..self.frames()).map(|frame| self.frame_file(name, frame)).collect();
            let pvd = pvd_collection(self.times.iter().copied().zip(files.iter().map(String::as_str)));
            let path = self.dir.join(format!("{name}.pvd"));
            write_atomic(&path, pvd.as_bytes()).map_err(|source| WriteError { path, source })?;
        }
        Ok(())
    }

    /// `NAME_NNNNNN.EXT`.
    fn frame_file(&self, name: &str, frame: usize) -> String {
        format!("{name}_{frame:06}.{}", self.extension)
    }
}

/// What is wrong with a scene file: unreadable, malformed at a key, or a value out of its range.
/// Every message starts with the file and the key path, in the same words for every scene kind
/// (the solvers' scene errors and the coupled scene's wrap it).
#[derive(Debug, thiserror::Error)]
pub enum SceneFileError {
    #[error("{path}: cannot read the scene file: {source}", path = .path.display())]
    Read { path: PathBuf, source: std::io::Error },
    /// Malformed TOML, unknown key, missing key or value of the wrong type.
    #[error("{path}: key `{key}`: {message}", path = .path.display())]
    Parse { path: PathBuf, key: String, message: String },
    /// A value of the right type outside its allowed range, or keys that do not go together.
    #[error("{path}: key `{key}`: expected {expected}, found {found}", path = .path.display())]
    Invalid { path: PathBuf, key: String, expected: String, found: String },
}

impl SceneFileError {
    pub fn parse(path: &Path, e: TomlError) -> Self {
        Self::Parse { path: path.to_path_buf(), key: e.key, message: e.message }
    }

    pub fn invalid(path: &Path, key: &str, expected: impl Into<String>, found: impl std::fmt::Display) -> Self {
        Self::Invalid { path: path.to_path_buf(), key: key.to_string(), expected: expected.into(), found: found.to_string() }
    }
}

/// The first unknown, missing or ill-typed key of a TOML text, or its syntax error.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TomlError {
    /// Key path (`column.grains[0].disks`), or `(top level)`.
    pub key: String,
    /// What was wrong, on one line, with the line and column where known.
    pub message: String,
}

/// Deserialises TOML, naming the key path and the place of the first error.
pub fn parse_toml<T: DeserializeOwned>(text: &str) -> Result<T, TomlError> {
    serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
        let key = match e.path().to_string() {
            k if k == "." => "(top level)".to_string(),
            k => k,
        };
        let inner = e.into_inner();
        let place = inner.span().map(|span| {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!(" (line {line}, column {column})")
        });
        TomlError { key, message: format!("{}{}", inner.message().trim_end().replace('\n', "; "), place.unwrap_or_default()) }
    })
}
