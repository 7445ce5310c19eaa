//! Reader of gmsh MSH 4.1 files, ASCII and binary, into a [`Mesh`].
//!
//! The parser is written here rather than taken from a crate: it must read `$PhysicalNames`, give
//! line numbers (ASCII) or byte offsets (binary) in its errors, and never panic on any input.

use std::collections::HashMap;
use std::fmt::Display;
use std::path::{Path, PathBuf};

use super::{BoundaryEdge, Mesh};

/// Why a mesh file could not be read. Every message names the file, and says what was expected
/// and what was found.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read at all.
    #[error("cannot read mesh file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// `$MeshFormat` names another version than 4.1.
    #[error("{}: MSH format version {found} is not supported; expected version 4.1 (gmsh option `-format msh41`)", path.display())]
    Version { path: PathBuf, found: String },
    /// Truncated file, malformed number, missing `$End…` marker or other syntax error. `location` is
    /// `line N` in ASCII files and `byte offset N` in binary files.
    #[error("{}: {section}, {location}: expected {expected}, found {found}", path.display())]
    Syntax { path: PathBuf, section: String, location: String, expected: String, found: String },
    /// A section the reader needs is absent.
    #[error("{}: no {section} section; expected one (gmsh writes it in every MSH 4.1 file)", path.display())]
    MissingSection { path: PathBuf, section: String },
    /// No `$PhysicalNames` section, so boundaries and domain have no names.
    #[error(
        "{}: no $PhysicalNames section; expected named physical groups (1D groups name the boundaries, 2D groups form the fluid domain)",
        path.display()
    )]
    MissingPhysicalNames { path: PathBuf },
    /// A 1D or 2D physical group used by an entity has no (or an empty) name in `$PhysicalNames`.
    #[error(
        "{}: {dim}D physical group {tag} (used by {entity}) has no name; expected a name in $PhysicalNames for every 1D and 2D physical group",
        path.display()
    )]
    UnnamedPhysicalGroup { path: PathBuf, dim: i32, tag: i32, entity: String },
    /// No 2D physical group, or no triangle in it: there is no fluid domain.
    #[error("{}: no fluid domain; expected at least one 2D physical group (Physical Surface) holding triangles, found {found}", path.display())]
    NoDomain { path: PathBuf, found: String },
    /// An element of a type this reader does not take (anything but 3-node triangles in the
    /// domain and 2-node lines on the boundaries, e.g. quadrangles or second-order elements).
    #[error("{}: element {element} in {entity} has type {element_type} ({type_name}); expected {expected}", path.display())]
    UnsupportedElement { path: PathBuf, element: u64, element_type: i32, type_name: String, entity: String, expected: String },
    /// A meshed surface that belongs to no 2D physical group.
    #[error(
        "{}: surface {entity} holds {count} element(s) but belongs to no 2D physical group; expected every meshed surface to be part of the fluid domain",
        path.display()
    )]
    UnassignedSurface { path: PathBuf, entity: i32, count: usize },
    /// An element names a node tag that `$Nodes` does not define.
    #[error("{}: element {element} refers to node {node}; expected a node tag defined in $Nodes", path.display())]
    UnknownNode { path: PathBuf, element: u64, node: u64 },
    /// A triangle of (nearly) zero area.
    #[error(
        "{}: triangle element {element} is degenerate: |area| = {area:.3e}; expected at least 1e-12 h² = {threshold:.3e} (h = {h:.3e}, the mean edge length)",
        path.display()
    )]
    DegenerateTriangle { path: PathBuf, element: u64, area: f64, h: f64, threshold: f64 },
    /// A boundary line element that is no edge of the domain's triangles.
    #[error("{}: boundary element {element} of \"{boundary}\" (nodes {} and {}) is off the domain: {detail}", path.display(), nodes[0], nodes[1])]
    BoundaryOffDomain { path: PathBuf, element: u64, boundary: String, nodes: [u64; 2], detail: String },
    /// Nodes that no domain triangle uses.
    #[error("{}: {count} node(s) belong to no domain triangle, the first being node {node}; expected every node to be a triangle vertex", path.display())]
    UnreferencedNodes { path: PathBuf, node: u64, count: usize },
    /// Any other inconsistency between sections (duplicate tags, unknown entities, non-planar nodes…).
    #[error("{}: {message}", path.display())]
    Inconsistent { path: PathBuf, message: String },
}

/// Reads a gmsh MSH 4.1 file (ASCII or binary, either endianness, `size_t` of 4 or 8 bytes).
///
/// - Physical groups define the mesh: every named 1D physical group (Physical Curve) is a boundary,
///   `boundaries` listing the 1D names in `$PhysicalNames` order (groups of the same name are one
///   boundary); the 2D physical groups (one or more Physical Surfaces) together are the fluid
///   domain. Entities are tied to physical tags by `$Entities`.
/// - The domain's elements must be 3-node triangles (type 2) and the boundaries' 2-node lines
///   (type 1). Lines become `boundary_edges`, once per boundary of their curve, oriented with the
///   domain on their left (counter-clockwise) when the edge bounds a single triangle, as given
///   otherwise. Elements of 0D entities and of curves without physical group are ignored.
/// - Nodes are numbered 0..n in the order of their gmsh tags; triangles are made counter-clockwise.
///
/// Errors rather than silent fixes: another version than 4.1; elements other than the above
/// inside the domain or on a boundary (or 3D elements); no `$PhysicalNames`, or a used 1D/2D
/// physical group without a name; no 2D physical group; a meshed surface outside every 2D
/// physical group; a boundary line that is not an edge of a domain triangle; a degenerate
/// triangle, |area| ≤ 1e-12 h² with h the mean edge length of the triangles; a node that no
/// domain triangle uses (gmsh writes only the nodes of the saved elements, so its output passes);
/// nodes off a plane z = const; and every syntax error: truncation, malformed or non-finite
/// numbers, missing `$End…` markers, named by section and line (ASCII) or byte offset (binary).
pub fn read_msh(path: &Path) -> Result<Mesh, MeshError> {
    let data = std::fs::read(path).map_err(|source| MeshError::Io { path: path.to_path_buf(), source })?;
    let mut reader = Reader { path, data: &data, pos: 0, binary: false, big_endian: false, size_t: 8, section: String::new() };
    let file = reader.file()?;
    build(&reader, file)
}

/// The sections of a file as read, before any check across sections.
#[derive(Default)]
struct MshFile {
    physical_names: Option<Vec<PhysicalName>>,
    /// Physical tags of each entity, by (dimension, entity tag).
    entities: Option<HashMap<(i32, i32), Vec<i32>>>,
    /// (tag, coordinates) in file order.
    nodes: Option<Vec<(u64, [f64; 3])>>,
    elements: Option<Vec<ElementBlock>>,
}

struct PhysicalName {
    dim: i32,
    tag: i32,
    name: String,
}

struct ElementBlock {
    /// Byte position of the block header, for messages.
    pos: usize,
    dim: i32,
    entity: i32,
    element_type: i32,
    count: usize,
    first_tag: Option<u64>,
    /// Element tags and node tags, kept for lines and triangles only.
    tags: Vec<u64>,
    nodes: Vec<u64>,
}

/// A cursor over the file's bytes that knows the current section, for messages.
struct Reader<'a> {
    path: &'a Path,
    data: &'a [u8],
    pos: usize,
    binary: bool,
    big_endian: bool,
    size_t: usize,
    section: String,
}

impl<'a> Reader<'a> {
    fn location(&self, pos: usize) -> String {
        if self.binary {
            format!("byte offset {pos}")
        } else {
            let before = self.data.get(..pos).unwrap_or(self.data);
            format!("line {}", 1 + before.iter().filter(|&&b| b == b'\n').count())
        }
    }

    fn error(&self, pos: usize, expected: impl Display, found: impl Display) -> MeshError {
        MeshError::Syntax {
            path: self.path.to_path_buf(),
            section: self.section.clone(),
            location: self.location(pos),
            expected: expected.to_string(),
            found: found.to_string(),
        }
    }

    fn skip_whitespace(&mut self) {
        while self.data.get(self.pos).is_some_and(u8::is_ascii_whitespace) {
            self.pos += 1;
        }
    }

    /// The next whitespace-delimited word and its position; empty at the end of the file.
    fn word(&mut self) -> (usize, &'a [u8]) {
        self.skip_whitespace();
        let start = self.pos;
        while self.data.get(self.pos).is_some_and(|b| !b.is_ascii_whitespace()) {
            self.pos += 1;
        }
        (start, self.data.get(start..self.pos).unwrap_or_default())
    }

    /// An ASCII number, whatever the file type (`$MeshFormat` and `$PhysicalNames` are ASCII).
    /// On error, `what` and `kind` together say what was expected (joined only then: this runs
    /// for every number of the file).
    fn ascii<T: std::str::FromStr>(&mut self, what: &str, kind: &str) -> Result<(usize, T), MeshError> {
        let (pos, word) = self.word();
        match std::str::from_utf8(word).ok().and_then(|s| s.parse().ok()) {
            Some(value) => Ok((pos, value)),
            None => Err(self.error(pos, format!("{what}{kind}"), show(word))),
        }
    }

    fn bytes<const N: usize>(&mut self, what: &str, kind: &str) -> Result<[u8; N], MeshError> {
        match self.data.get(self.pos..).and_then(|rest| rest.get(..N)) {
            Some(slice) => {
                let mut bytes = [0; N];
                bytes.copy_from_slice(slice);
                self.pos += N;
                Ok(bytes)
            }
            None => {
                let left = self.data.len().saturating_sub(self.pos);
                Err(self.error(self.pos, format!("{what}{kind}"), format!("end of file (only {left} bytes left)")))
            }
        }
    }

    fn int(&mut self, what: &str) -> Result<i32, MeshError> {
        const KIND: &str = " (an integer)";
        if !self.binary {
            return Ok(self.ascii(what, KIND)?.1);
        }
        let bytes = self.bytes::<4>(what, KIND)?;
        Ok(if self.big_endian { i32::from_be_bytes(bytes) } else { i32::from_le_bytes(bytes) })
    }

    fn size(&mut self, what: &str) -> Result<u64, MeshError> {
        const KIND: &str = " (an unsigned integer)";
        if !self.binary {
            return Ok(self.ascii(what, KIND)?.1);
        }
        Ok(match (self.size_t, self.big_endian) {
            (4, false) => u32::from_le_bytes(self.bytes(what, KIND)?).into(),
            (4, true) => u32::from_be_bytes(self.bytes(what, KIND)?).into(),
            (_, false) => u64::from_le_bytes(self.bytes(what, KIND)?),
            (_, true) => u64::from_be_bytes(self.bytes(what, KIND)?),
        })
    }

    fn count(&mut self, what: &str) -> Result<usize, MeshError> {
        self.skip_whitespace_if_ascii();
        let pos = self.pos;
        let value = self.size(what)?;
        usize::try_from(value).map_err(|_| self.error(pos, format!("{what} that fits in memory"), value))
    }

    fn double(&mut self, what: &str) -> Result<f64, MeshError> {
        const KIND: &str = " (a finite number)";
        let (pos, value, word) = if self.binary {
            let pos = self.pos;
            let bits = self.bytes::<8>(what, KIND)?;
            (pos, Some(f64::from_bits(if self.big_endian { u64::from_be_bytes(bits) } else { u64::from_le_bytes(bits) })), None)
        } else {
            let (pos, word) = self.word();
            (pos, std::str::from_utf8(word).ok().and_then(|s| s.parse::<f64>().ok()), Some(word))
        };
        match value {
            Some(value) if value.is_finite() => Ok(value),
            _ => {
                let found = word.map_or_else(|| value.unwrap_or(f64::NAN).to_string(), show);
                Err(self.error(pos, format!("{what}{KIND}"), found))
            }
        }
    }

    fn skip_whitespace_if_ascii(&mut self) {
        if !self.binary {
            self.skip_whitespace();
        }
    }

    /// Consumes the rest of a header line up to and including its newline: binary data start
    /// right after it (and may begin with bytes that look like whitespace).
    fn end_of_line(&mut self) -> Result<(), MeshError> {
        while matches!(self.data.get(self.pos), Some(b' ' | b'\t' | b'\r')) {
            self.pos += 1;
        }
        match self.data.get(self.pos) {
            Some(b'\n') => {
                self.pos += 1;
                Ok(())
            }
            Some(byte) => Err(self.error(self.pos, "the end of the line", format!("byte {:?}", char::from(*byte)))),
            None => Err(self.error(self.pos, "the end of the line", "end of file")),
        }
    }

    fn start_binary_data(&mut self) -> Result<(), MeshError> {
        if self.binary {
            self.end_of_line()?;
        }
        Ok(())
    }

    fn expect(&mut self, marker: &str) -> Result<(), MeshError> {
        let (pos, word) = self.word();
        if word == marker.as_bytes() {
            Ok(())
        } else {
            Err(self.error(pos, marker, show(word)))
        }
    }

    fn file(&mut self) -> Result<MshFile, MeshError> {
        self.section = "start of file".into();
        let (pos, word) = self.word();
        if word != b"$MeshFormat" {
            return Err(self.error(pos, "$MeshFormat (a gmsh .msh file starts with it)", show(word)));
        }
        self.section = "$MeshFormat section".into();
        self.mesh_format()?;
        let mut file = MshFile::default();
        loop {
            self.section = "between sections".into();
            let (pos, word) = self.word();
            if word.is_empty() {
                return Ok(file);
            }
            let Some(name) = word.strip_prefix(b"$").filter(|name| !name.is_empty() && !name.starts_with(b"End")) else {
                return Err(self.error(pos, "a section start such as $Nodes", show(word)));
            };
            let name = String::from_utf8_lossy(name).into_owned();
            self.section = format!("${name} section");
            let duplicate = match name.as_str() {
                "MeshFormat" => true,
                "PhysicalNames" => file.physical_names.replace(self.physical_names()?).is_some(),
                "Entities" => file.entities.replace(self.entities()?).is_some(),
                "Nodes" => file.nodes.replace(self.nodes()?).is_some(),
                "Elements" => file.elements.replace(self.elements()?).is_some(),
                _ => {
                    self.skip_section(pos, &name)?;
                    false
                }
            };
            if duplicate {
                return Err(self.error(pos, format!("a single ${name} section"), "a second one"));
            }
        }
    }

    fn mesh_format(&mut self) -> Result<(), MeshError> {
        let (pos, version) = self.word();
        if version.is_empty() {
            return Err(self.error(pos, "the format version 4.1", "end of file"));
        }
        if version != b"4.1" {
            return Err(MeshError::Version { path: self.path.to_path_buf(), found: String::from_utf8_lossy(version).into_owned() });
        }
        let (pos, file_type) = self.ascii::<i64>("the file type (0 for ASCII, 1 for binary)", "")?;
        let binary = match file_type {
            0 => false,
            1 => true,
            other => return Err(self.error(pos, "the file type 0 (ASCII) or 1 (binary)", other)),
        };
        // In a binary file, locations from here on are byte offsets.
        self.binary = binary;
        let (pos, data_size) = self.ascii::<i64>("the data size", " (an integer)")?;
        if binary {
            self.size_t = match data_size {
                4 => 4,
                8 => 8,
                other => return Err(self.error(pos, "the data size 4 or 8 (bytes in a size_t)", other)),
            };
            self.end_of_line()?;
            let pos = self.pos;
            let bytes = self.bytes::<4>("the binary endianness check integer 1", "")?;
            self.big_endian = if i32::from_le_bytes(bytes) == 1 {
                false
            } else if i32::from_be_bytes(bytes) == 1 {
                true
            } else {
                return Err(self.error(pos, "the binary endianness check integer 1", format!("the bytes {bytes:02x?}")));
            };
        }
        self.expect("$EndMeshFormat")
    }

    /// `$PhysicalNames` is ASCII even in binary files.
    fn physical_names(&mut self) -> Result<Vec<PhysicalName>, MeshError> {
        let (_, count) = self.ascii::<usize>("the number of physical names", " (an unsigned integer)")?;
        let mut names = Vec::new();
        for _ in 0..count {
            let (_, dim) = self.ascii::<i32>("the dimension of a physical group", " (an integer)")?;
            let (_, tag) = self.ascii::<i32>("the tag of a physical group", " (an integer)")?;
            self.skip_whitespace();
            let start = self.pos;
            if self.data.get(start) != Some(&b'"') {
                let (_, word) = self.word();
                return Err(self.error(start, "a physical name in double quotes", show(word)));
            }
            let rest = self.data.get(start + 1..).unwrap_or_default();
            let end = rest.iter().position(|&b| b == b'"' || b == b'\n');
            let Some(name) = end.filter(|&end| rest.get(end) == Some(&b'"')).and_then(|end| rest.get(..end)) else {
                self.pos = start + 1 + end.unwrap_or(rest.len());
                let found = if end.is_some() { "the end of the line" } else { "end of file" };
                return Err(self.error(self.pos, "the closing double quote of a physical name", found));
            };
            let Ok(name) = std::str::from_utf8(name) else {
                return Err(self.error(start, "a physical name in UTF-8", show(name)));
            };
            self.pos = start + name.len() + 2;
            names.push(PhysicalName { dim, tag, name: name.to_owned() });
        }
        self.expect("$EndPhysicalNames")?;
        Ok(names)
    }

    fn entities(&mut self) -> Result<HashMap<(i32, i32), Vec<i32>>, MeshError> {
        self.start_binary_data()?;
        let mut counts = [0; 4];
        for (count, kind) in counts.iter_mut().zip(["points", "curves", "surfaces", "volumes"]) {
            *count = self.count(&format!("the number of {kind}"))?;
        }
        let mut entities = HashMap::new();
        for (dim, count) in (0..).zip(counts) {
            for _ in 0..count {
                self.skip_whitespace_if_ascii();
                let pos = self.pos;
                let tag = self.int(&format!("the tag of a {}", entity_kind(dim)))?;
                let coordinates = if dim == 0 { "point coordinate" } else { "bounding box coordinate" };
                for _ in 0..if dim == 0 { 3 } else { 6 } {
                    self.double(coordinates)?;
                }
                let physical_count = self.count("the number of physical tags")?;
                let mut physical = Vec::new();
                for _ in 0..physical_count {
                    physical.push(self.int("a physical tag")?);
                }
                if dim > 0 {
                    for _ in 0..self.count("the number of bounding entities")? {
                        self.int("the tag of a bounding entity")?;
                    }
                }
                if entities.insert((dim, tag), physical).is_some() {
                    return Err(self.error(pos, format!("a new {} tag", entity_kind(dim)), format!("{} {tag} again", entity_kind(dim))));
                }
            }
        }
        self.expect("$EndEntities")?;
        Ok(entities)
    }

    /// Reads a block header's entity dimension, checked to be 0..=3.
    fn dimension(&mut self) -> Result<i32, MeshError> {
        self.skip_whitespace_if_ascii();
        let pos = self.pos;
        match self.int("the entity dimension")? {
            dim @ 0..=3 => Ok(dim),
            other => Err(self.error(pos, "an entity dimension of 0, 1, 2 or 3", other)),
        }
    }

    fn nodes(&mut self) -> Result<Vec<(u64, [f64; 3])>, MeshError> {
        self.start_binary_data()?;
        let blocks = self.count("the number of node blocks")?;
        let total = self.count("the number of nodes")?;
        self.size("the minimum node tag")?;
        self.size("the maximum node tag")?;
        let mut nodes = Vec::new();
        for _ in 0..blocks {
            let dim = self.dimension()?;
            self.int("the entity tag of a node block")?;
            self.skip_whitespace_if_ascii();
            let pos = self.pos;
            let parametric = match self.int("the parametric flag")? {
                0 => false,
                1 => true,
                other => return Err(self.error(pos, "the parametric flag 0 or 1", other)),
            };
            let count = self.count("the number of nodes in the block")?;
            let first = nodes.len();
            for _ in 0..count {
                nodes.push((self.size("a node tag")?, [0.0; 3]));
            }
            for node in nodes.get_mut(first..).unwrap_or_default() {
                for (x, what) in node.1.iter_mut().zip(["a node's x coordinate", "a node's y coordinate", "a node's z coordinate"]) {
                    *x = self.double(what)?;
                }
                if parametric {
                    for _ in 0..dim {
                        self.double("a node's parametric coordinate")?;
                    }
                }
            }
        }
        self.skip_whitespace_if_ascii();
        if nodes.len() != total {
            return Err(self.error(self.pos, format!("{total} nodes, as the section header announces"), format!("{} nodes", nodes.len())));
        }
        self.expect("$EndNodes")?;
        Ok(nodes)
    }

    fn elements(&mut self) -> Result<Vec<ElementBlock>, MeshError> {
        self.start_binary_data()?;
        let block_count = self.count("the number of element blocks")?;
        let total = self.count("the number of elements")?;
        self.size("the minimum element tag")?;
        self.size("the maximum element tag")?;
        let mut blocks = Vec::new();
        let mut read = 0usize;
        for _ in 0..block_count {
            self.skip_whitespace_if_ascii();
            let pos = self.pos;
            let dim = self.dimension()?;
            let entity = self.int("the entity tag of an element block")?;
            self.skip_whitespace_if_ascii();
            let type_pos = self.pos;
            let element_type = self.int("the element type")?;
            let Some((_, node_count)) = element_type_info(element_type) else {
                return Err(self.error(type_pos, "a gmsh element type with a fixed number of nodes", element_type));
            };
            let count = self.count("the number of elements in the block")?;
            let keep = matches!(element_type, 1 | 2);
            let mut block =
                ElementBlock { pos, dim, entity, element_type, count, first_tag: None, tags: Vec::new(), nodes: Vec::new() };
            for _ in 0..count {
                let tag = self.size("an element tag")?;
                block.first_tag.get_or_insert(tag);
                if keep {
                    block.tags.push(tag);
                }
                for _ in 0..node_count {
                    let node = self.size("a node tag of an element")?;
                    if keep {
                        block.nodes.push(node);
                    }
                }
            }
            read = read.saturating_add(count);
            blocks.push(block);
        }
        self.skip_whitespace_if_ascii();
        if read != total {
            return Err(self.error(self.pos, format!("{total} elements, as the section header announces"), format!("{read} elements")));
        }
        self.expect("$EndElements")?;
        Ok(blocks)
    }

    /// Skips a section this reader does not use, up to its `$End…` marker.
    fn skip_section(&mut self, start: usize, name: &str) -> Result<(), MeshError> {
        let marker = format!("$End{name}");
        let rest = self.data.get(self.pos..).unwrap_or_default();
        match rest.windows(marker.len()).position(|window| window == marker.as_bytes()) {
            Some(offset) => {
                self.pos += offset + marker.len();
                Ok(())
            }
            None => Err(self.error(start, format!("{marker} closing the section that starts here"), "end of file")),
        }
    }
}

/// A word of the file for a message: quoted, escaped and shortened.
fn show(word: &[u8]) -> String {
    if word.is_empty() {
        return "end of file".into();
    }
    let shown: String = word.escape_ascii().to_string().chars().take(40).collect();
    format!("\"{shown}{}\"", if word.len() > 40 { "…" } else { "" })
}

fn entity_kind(dim: i32) -> &'static str {
    ["point", "curve", "surface", "volume"].get(dim as usize).copied().unwrap_or("entity")
}

/// Name and node count of the gmsh element types with a fixed number of nodes.
fn element_type_info(element_type: i32) -> Option<(&'static str, usize)> {
    #[rustfmt::skip]
    const TYPES: &[(i32, &str, usize)] = &[
        (1, "Line 2", 2), (2, "Triangle 3", 3), (3, "Quadrilateral 4", 4), (4, "Tetrahedron 4", 4), (5, "Hexahedron 8", 8),
        (6, "Prism 6", 6), (7, "Pyramid 5", 5), (8, "Line 3", 3), (9, "Triangle 6", 6), (10, "Quadrilateral 9", 9),
        (11, "Tetrahedron 10", 10), (12, "Hexahedron 27", 27), (13, "Prism 18", 18), (14, "Pyramid 14", 14), (15, "Point", 1),
        (16, "Quadrilateral 8", 8), (17, "Hexahedron 20", 20), (18, "Prism 15", 15), (19, "Pyramid 13", 13),
        (20, "Triangle 9", 9), (21, "Triangle 10", 10), (22, "Triangle 12", 12), (23, "Triangle 15", 15),
        (24, "Triangle 15I", 15), (25, "Triangle 21", 21), (26, "Line 4", 4), (27, "Line 5", 5), (28, "Line 6", 6),
        (29, "Tetrahedron 20", 20), (30, "Tetrahedron 35", 35), (31, "Tetrahedron 56", 56), (32, "Tetrahedron 22", 22),
        (33, "Tetrahedron 28", 28), (36, "Quadrilateral 16", 16), (37, "Quadrilateral 25", 25), (38, "Quadrilateral 36", 36),
        (39, "Quadrilateral 12", 12), (40, "Quadrilateral 16I", 16), (41, "Quadrilateral 20", 20), (42, "Triangle 28", 28),
        (43, "Triangle 36", 36), (44, "Triangle 45", 45), (45, "Triangle 55", 55), (46, "Triangle 66", 66),
        (47, "Quadrilateral 49", 49), (48, "Quadrilateral 64", 64), (49, "Quadrilateral 81", 81), (50, "Quadrilateral 100", 100),
        (51, "Quadrilateral 121", 121), (52, "Triangle 18", 18), (53, "Triangle 21I", 21), (54, "Triangle 24", 24),
        (55, "Triangle 27", 27), (56, "Triangle 30", 30), (57, "Quadrilateral 24", 24), (58, "Quadrilateral 28", 28),
        (59, "Quadrilateral 32", 32), (60, "Quadrilateral 36I", 36), (61, "Quadrilateral 40", 40), (62, "Line 7", 7),
        (63, "Line 8", 8), (64, "Line 9", 9), (65, "Line 10", 10), (66, "Line 11", 11), (71, "Tetrahedron 84", 84),
        (72, "Tetrahedron 120", 120), (73, "Tetrahedron 165", 165), (74, "Tetrahedron 220", 220), (75, "Tetrahedron 286", 286),
        (79, "Tetrahedron 34", 34), (80, "Tetrahedron 40", 40), (81, "Tetrahedron 46", 46), (82, "Tetrahedron 52", 52),
        (83, "Tetrahedron 58", 58), (84, "Line 1", 1), (85, "Triangle 1", 1), (86, "Quadrilateral 1", 1),
        (87, "Tetrahedron 1", 1), (88, "Hexahedron 1", 1), (89, "Prism 1", 1), (92, "Hexahedron 64", 64),
        (93, "Hexahedron 125", 125), (94, "Hexahedron 216", 216), (95, "Hexahedron 343", 343), (96, "Hexahedron 512", 512),
        (97, "Hexahedron 729", 729), (98, "Hexahedron 1000", 1000), (99, "Hexahedron 32", 32), (100, "Hexahedron 44", 44),
        (101, "Hexahedron 56", 56), (102, "Hexahedron 68", 68), (103, "Hexahedron 80", 80), (104, "Hexahedron 92", 92),
        (105, "Hexahedron 104", 104), (118, "Pyramid 30", 30), (119, "Pyramid 55", 55), (120, "Pyramid 91", 91),
        (121, "Pyramid 140", 140), (122, "Pyramid 204", 204), (123, "Pyramid 285", 285), (124, "Pyramid 385", 385),
        (125, "Pyramid 21", 21), (126, "Pyramid 29", 29), (127, "Pyramid 37", 37), (128, "Pyramid 45", 45),
        (129, "Pyramid 53", 53), (130, "Pyramid 61", 61), (131, "Pyramid 69", 69), (132, "Pyramid 1", 1),
        (137, "Tetrahedron 16", 16),
    ];
    TYPES.iter().find(|(t, _, _)| *t == element_type).map(|&(_, name, nodes)| (name, nodes))
}

/// Checks the sections against each other and assembles the mesh.
fn build(reader: &Reader, file: MshFile) -> Result<Mesh, MeshError> {
    let path = || reader.path.to_path_buf();
    let inconsistent = |message: String| MeshError::Inconsistent { path: path(), message };
    let names = file.physical_names.ok_or_else(|| MeshError::MissingPhysicalNames { path: path() })?;
    let missing = |section: &str| MeshError::MissingSection { path: path(), section: section.into() };
    let entities = file.entities.ok_or_else(|| missing("$Entities"))?;
    let nodes = file.nodes.ok_or_else(|| missing("$Nodes"))?;
    let blocks = file.elements.ok_or_else(|| missing("$Elements"))?;

    // Physical names and boundaries.
    let mut name_of: HashMap<(i32, i32), &str> = HashMap::new();
    let mut boundaries: Vec<String> = Vec::new();
    let mut boundary_of: HashMap<i32, u32> = HashMap::new();
    for group in &names {
        if name_of.insert((group.dim, group.tag), &group.name).is_some() {
            return Err(inconsistent(format!(
                "$PhysicalNames names the {}D physical group {} twice; expected one name per group",
                group.dim, group.tag
            )));
        }
        if group.dim == 1 && !group.name.is_empty() {
            let index = match boundaries.iter().position(|b| *b == group.name) {
                Some(index) => index,
                None => {
                    boundaries.push(group.name.clone());
                    boundaries.len() - 1
                }
            };
            boundary_of.insert(group.tag, u32::try_from(index).map_err(|_| inconsistent("too many boundaries".into()))?);
        }
    }
    let mut keys: Vec<(i32, i32)> = entities.keys().copied().collect();
    keys.sort_unstable();
    for &(dim, tag) in keys.iter().filter(|(dim, _)| matches!(dim, 1 | 2)) {
        for &physical in entities.get(&(dim, tag)).into_iter().flatten() {
            if !matches!(name_of.get(&(dim, physical)), Some(name) if !name.is_empty()) {
                let entity = format!("{} {tag}", entity_kind(dim));
                return Err(MeshError::UnnamedPhysicalGroup { path: path(), dim, tag: physical, entity });
            }
        }
    }
    let group_names = |dim: i32, entity: i32| {
        let physical = entities.get(&(dim, entity)).map(Vec::as_slice).unwrap_or_default();
        let names: Vec<String> = physical.iter().map(|p| format!("\"{}\"", name_of.get(&(dim, *p)).unwrap_or(&"?"))).collect();
        names.join(", ")
    };
    if !entities.iter().any(|((dim, _), physical)| *dim == 2 && !physical.is_empty()) {
        let listed: Vec<String> = names.iter().filter(|g| g.dim == 2).map(|g| format!("\"{}\"", g.name)).collect();
        let found = if listed.is_empty() {
            "no 2D physical group".to_string()
        } else {
            format!("the 2D physical group(s) {} in $PhysicalNames but no surface in them", listed.join(", "))
        };
        return Err(MeshError::NoDomain { path: path(), found });
    }

    // Nodes, in the order of their tags.
    let mut nodes = nodes;
    nodes.sort_by_key(|(tag, _)| *tag);
    if let Some(pair) = nodes.windows(2).find(|pair| pair[0].0 == pair[1].0) {
        return Err(inconsistent(format!("$Nodes defines node {} twice; expected unique node tags", pair[0].0)));
    }
    if u32::try_from(nodes.len()).is_err() {
        return Err(inconsistent(format!("{} nodes; expected fewer than 2³² nodes", nodes.len())));
    }
    let index: HashMap<u64, u32> = nodes.iter().zip(0..).map(|((tag, _), i)| (*tag, i)).collect();
    let node_index = |element: u64, node: u64| index.get(&node).copied().ok_or(MeshError::UnknownNode { path: path(), element, node });

    // Elements.
    let mut triangles: Vec<(u64, [u32; 3])> = Vec::new();
    let mut lines: Vec<(u64, [u64; 2], Vec<u32>)> = Vec::new();
    for block in &blocks {
        let element = block.first_tag.unwrap_or_default();
        let unsupported = |entity: String, expected: &str| MeshError::UnsupportedElement {
            path: path(),
            element,
            element_type: block.element_type,
            type_name: element_type_info(block.element_type).map_or("unknown", |(name, _)| name).to_string(),
            entity,
            expected: expected.to_string(),
        };
        if block.count == 0 || block.dim == 0 {
            continue;
        }
        if block.dim == 3 {
            return Err(unsupported(format!("volume {}", block.entity), "a 2D mesh: no 3D elements"));
        }
        let Some(physical) = entities.get(&(block.dim, block.entity)) else {
            return Err(inconsistent(format!(
                "the element block at {} lies on {} {}; expected an entity listed in $Entities",
                reader.location(block.pos),
                entity_kind(block.dim),
                block.entity
            )));
        };
        let entity = || format!("{} {} (physical group {})", entity_kind(block.dim), block.entity, group_names(block.dim, block.entity));
        if block.dim == 1 {
            if physical.is_empty() {
                continue;
            }
            if block.element_type != 1 {
                return Err(unsupported(entity(), "type 1 (Line 2): boundaries must be meshed with 2-node lines"));
            }
            let mut on: Vec<u32> = physical.iter().filter_map(|p| boundary_of.get(p).copied()).collect();
            on.sort_unstable();
            on.dedup();
            for (&tag, pair) in block.tags.iter().zip(block.nodes.chunks_exact(2)) {
                lines.push((tag, [pair[0], pair[1]], on.clone()));
            }
        } else {
            if physical.is_empty() {
                return Err(MeshError::UnassignedSurface { path: path(), entity: block.entity, count: block.count });
            }
            if block.element_type != 2 {
                return Err(unsupported(entity(), "type 2 (Triangle 3): the domain must be meshed with 3-node (linear) triangles"));
            }
            for (&tag, triple) in block.tags.iter().zip(block.nodes.chunks_exact(3)) {
                triangles.push((tag, [node_index(tag, triple[0])?, node_index(tag, triple[1])?, node_index(tag, triple[2])?]));
            }
        }
    }
    if triangles.is_empty() {
        return Err(MeshError::NoDomain { path: path(), found: "2D physical groups without any triangle".into() });
    }

    // Degenerate triangles, orientation.
    let point = |i: u32| nodes.get(i as usize).map_or([0.0; 2], |(_, x)| [x[0], x[1]]);
    let signed_area = |t: [u32; 3]| {
        let [a, b, c] = t.map(point);
        0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    };
    let length = |i: u32, j: u32| {
        let (a, b) = (point(i), point(j));
        (b[0] - a[0]).hypot(b[1] - a[1])
    };
    let perimeters: f64 = triangles.iter().map(|(_, [a, b, c])| length(*a, *b) + length(*b, *c) + length(*c, *a)).sum();
    let h = perimeters / (3 * triangles.len()) as f64;
    let threshold = 1e-12 * h * h;
    for (tag, triangle) in &mut triangles {
        let area = signed_area(*triangle);
        if area.abs() <= threshold {
            return Err(MeshError::DegenerateTriangle { path: path(), element: *tag, area: area.abs(), h, threshold });
        }
        if area < 0.0 {
            triangle.swap(1, 2);
        }
    }

    // Boundary edges: edges of the triangles, oriented as in their triangle.
    let mut used = vec![false; nodes.len()];
    let mut edges: HashMap<(u32, u32), ([u32; 2], usize)> = HashMap::new();
    for (_, [a, b, c]) in &triangles {
        for (i, j) in [(*a, *b), (*b, *c), (*c, *a)] {
            edges.entry((i.min(j), i.max(j))).or_insert(([i, j], 0)).1 += 1;
            if let Some(u) = used.get_mut(i as usize) {
                *u = true;
            }
        }
    }
    let mut boundary_edges = Vec::new();
    for (tag, [ta, tb], on) in &lines {
        let (a, b) = (node_index(*tag, *ta)?, node_index(*tag, *tb)?);
        let off = |detail: String| MeshError::BoundaryOffDomain {
            path: path(),
            element: *tag,
            boundary: on.first().and_then(|&i| boundaries.get(i as usize)).cloned().unwrap_or_default(),
            nodes: [*ta, *tb],
            detail,
        };
        for (node, i) in [(ta, a), (tb, b)] {
            if !used.get(i as usize).copied().unwrap_or(false) {
                return Err(off(format!("node {node} belongs to no domain triangle; expected nodes of the domain")));
            }
        }
        let Some(&(oriented, count)) = edges.get(&(a.min(b), a.max(b))) else {
            return Err(off(format!("nodes {ta} and {tb} are joined by no triangle edge; expected an edge of a domain triangle")));
        };
        let nodes = if count == 1 { oriented } else { [a, b] };
        boundary_edges.extend(on.iter().map(|&boundary| BoundaryEdge { nodes, boundary }));
    }

    // Every node must be a triangle vertex.
    let mut unused = nodes.iter().zip(&used).filter(|(_, used)| !**used).map(|((tag, _), _)| *tag);
    if let Some(node) = unused.next() {
        return Err(MeshError::UnreferencedNodes { path: path(), node, count: 1 + unused.count() });
    }

    // The mesh lies in a plane z = const.
    let (mut low, mut high) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for (_, x) in &nodes {
        for k in 0..2 {
            low[k] = low[k].min(x[k]);
            high[k] = high[k].max(x[k]);
        }
    }
    let extent = (high[0] - low[0]).max(high[1] - low[1]);
    if let Some(((tag0, x0), (tag, x))) = nodes.first().and_then(|first| {
        nodes.iter().find(|(_, x)| (x[2] - first.1[2]).abs() > 1e-10 * extent).map(|node| (first, node))
    }) {
        return Err(inconsistent(format!(
            "node {tag} has z = {}, node {tag0} z = {}; expected a planar mesh, all nodes at the same z",
            x[2], x0[2]
        )));
    }

    Ok(Mesh {
        nodes: nodes.iter().map(|(_, x)| [x[0], x[1]]).collect(),
        triangles: triangles.into_iter().map(|(_, t)| t).collect(),
        boundary_edges,
        boundaries,
    })
}
