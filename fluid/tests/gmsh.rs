//! Reading gmsh MSH 4.1 meshes: hand-written ASCII unit squares (tests/meshes/square*.msh), their
//! binary versions written here, and a reference mesh made by gmsh itself (a rectangle with a
//! circular hole, tests/meshes/hole_{ascii,binary}.msh, produced from tests/meshes/ with gmsh
//! 4.15.2 from PyPI by `gmsh hole.geo -2 -format msh41 -o hole_ascii.msh` and
//! `gmsh hole.geo -2 -format msh41 -bin -o hole_binary.msh`; see hole.geo).

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use fluid::mesh::{read_msh, BoundaryEdge, Mesh, MeshError};

fn mesh_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/meshes").join(name)
}

fn text(name: &str) -> String {
    std::fs::read_to_string(mesh_file(name)).expect("test mesh is readable")
}

/// Writes `bytes` to a scratch file named `name` (unique per test) and returns its path.
fn scratch(name: &str, bytes: &[u8]) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("gmsh");
    std::fs::create_dir_all(&dir).expect("scratch directory");
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("scratch file written");
    path
}

fn read_bytes(name: &str, bytes: &[u8]) -> Result<Mesh, MeshError> {
    read_msh(&scratch(name, bytes))
}

/// `text` with `from` (which must occur) replaced by `to`.
fn edit(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "test edit: {from:?} not found");
    text.replacen(from, to, 1)
}

/// Reads a file that must fail; checks that the message names the file and returns the error.
fn failure(name: &str, bytes: &[u8]) -> (MeshError, String) {
    let path = scratch(name, bytes);
    let error = read_msh(&path).expect_err("reading must fail");
    let message = error.to_string();
    assert!(message.contains(&path.display().to_string()), "message does not name the file: {message}");
    (error, message)
}

/// Reads each `(name, text, parts)` file, which must fail, and checks that its message names
/// the file and contains each of `parts`.
fn assert_failures<'a>(cases: impl IntoIterator<Item = (&'a str, String, Vec<&'a str>)>) {
    for (name, text, parts) in cases {
        let (_, message) = failure(&format!("{name}.msh"), text.as_bytes());
        assert_contains(&message, &parts);
    }
}

fn assert_contains(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(message.contains(part), "message lacks {part:?}: {message}");
    }
}

/// Line number of the end of `text` (where a reader hits the end of a truncated file).
fn last_line(text: &str) -> usize {
    1 + text.matches('\n').count()
}

// ---------------------------------------------------------------------------------------------
// Binary writer: re-encodes a well-formed ASCII MSH 4.1 file as binary MSH 4.1.

struct Binary<'a> {
    tokens: std::vec::IntoIter<&'a str>,
    out: Vec<u8>,
    size_t: usize,
    big_endian: bool,
}

impl Binary<'_> {
    fn token(&mut self) -> &str {
        self.tokens.next().expect("ASCII test mesh is well formed")
    }
    fn int(&mut self) -> i32 {
        let value: i32 = self.token().parse().expect("integer");
        self.out.extend(if self.big_endian { value.to_be_bytes() } else { value.to_le_bytes() });
        value
    }
    fn size(&mut self) -> usize {
        let value: u64 = self.token().parse().expect("unsigned integer");
        match (self.size_t, self.big_endian) {
            (4, false) => self.out.extend(u32::try_from(value).expect("fits in 4 bytes").to_le_bytes()),
            (4, true) => self.out.extend(u32::try_from(value).expect("fits in 4 bytes").to_be_bytes()),
            (_, false) => self.out.extend(value.to_le_bytes()),
            (_, true) => self.out.extend(value.to_be_bytes()),
        }
        value as usize
    }
    fn double(&mut self) {
        let value: f64 = self.token().parse().expect("number");
        self.out.extend(if self.big_endian { value.to_be_bytes() } else { value.to_le_bytes() });
    }
    fn entities(&mut self) {
        let counts = [self.size(), self.size(), self.size(), self.size()];
        for (dim, count) in counts.into_iter().enumerate() {
            for _ in 0..count {
                self.int();
                for _ in 0..if dim == 0 { 3 } else { 6 } {
                    self.double();
                }
                for _ in 0..self.size() {
                    self.int();
                }
                if dim > 0 {
                    for _ in 0..self.size() {
                        self.int();
                    }
                }
            }
        }
    }
    /// The blocks of a `$Nodes` or `$Elements` section: after the section's block count, total
    /// count and tag range, each block's header (entity dimension, entity tag, a third integer:
    /// parametric flag or element type, and its count), then `body` for the block's data.
    fn blocks(&mut self, body: impl Fn(&mut Self, i32, i32, usize)) {
        let blocks = self.size();
        for _ in 0..3 {
            self.size();
        }
        for _ in 0..blocks {
            let (dim, _, third, count) = (self.int(), self.int(), self.int(), self.size());
            body(self, dim, third, count);
        }
    }
    fn nodes(&mut self) {
        self.blocks(|binary, dim, parametric, count| {
            for _ in 0..count {
                binary.size();
            }
            for _ in 0..count * (3 + (parametric * dim) as usize) {
                binary.double();
            }
        });
    }
    fn elements(&mut self) {
        self.blocks(|binary, _, element_type, count| {
            let nodes = match element_type {
                15 => 1,
                1 => 2,
                2 => 3,
                3 => 4,
                9 => 6,
                other => panic!("test writer: element type {other}"),
            };
            for _ in 0..count * (1 + nodes) {
                binary.size();
            }
        });
    }
}

/// The binary MSH 4.1 file with the content of the ASCII file `ascii`.
fn to_binary(ascii: &str, size_t: usize, big_endian: bool) -> Vec<u8> {
    let mut out = Vec::new();
    let mut lines = ascii.lines();
    while let Some(line) = lines.next() {
        match line.trim() {
            "$MeshFormat" => {
                assert_eq!(lines.next().map(str::trim), Some("4.1 0 8"));
                assert_eq!(lines.next().map(str::trim), Some("$EndMeshFormat"));
                out.extend(format!("$MeshFormat\n4.1 1 {size_t}\n").bytes());
                out.extend(if big_endian { 1i32.to_be_bytes() } else { 1i32.to_le_bytes() });
                out.extend(b"\n$EndMeshFormat\n");
            }
            section @ ("$Entities" | "$Nodes" | "$Elements") => {
                let end = format!("$End{}", &section[1..]);
                let tokens: Vec<&str> = lines.by_ref().take_while(|l| l.trim() != end).flat_map(str::split_whitespace).collect();
                let mut binary = Binary { tokens: tokens.into_iter(), out: format!("{section}\n").into_bytes(), size_t, big_endian };
                match section {
                    "$Entities" => binary.entities(),
                    "$Nodes" => binary.nodes(),
                    _ => binary.elements(),
                }
                assert!(binary.tokens.next().is_none(), "test writer: tokens left over in {section}");
                out.extend(binary.out);
                out.extend(format!("\n{end}\n").bytes());
            }
            _ => {
                out.extend(line.bytes());
                out.push(b'\n');
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Geometry helpers.

fn total_area(mesh: &Mesh) -> f64 {
    (0..mesh.triangles.len()).map(|t| mesh.area(t)).sum()
}

fn assert_valid(mesh: &Mesh, area: f64) {
    for t in 0..mesh.triangles.len() {
        assert!(mesh.area(t) > 0.0, "triangle {t} is not counter-clockwise");
        assert!(mesh.triangles[t].iter().all(|&i| (i as usize) < mesh.nodes.len()));
    }
    let sum = total_area(mesh);
    assert!(((sum - area) / area).abs() < 1e-12, "area {sum} != {area}");
    // Every node is a vertex; every boundary edge is an edge of a triangle, with the domain on its left.
    let used: HashSet<u32> = mesh.triangles.iter().flatten().copied().collect();
    assert_eq!(used.len(), mesh.nodes.len());
    let directed: HashSet<[u32; 2]> = mesh.triangles.iter().flat_map(|&[a, b, c]| [[a, b], [b, c], [c, a]]).collect();
    for edge in &mesh.boundary_edges {
        assert!(directed.contains(&edge.nodes), "boundary edge {:?} is not counter-clockwise", edge.nodes);
        assert!((edge.boundary as usize) < mesh.boundaries.len());
    }
}

fn edges_of<'a>(mesh: &'a Mesh, name: &str) -> impl Iterator<Item = &'a BoundaryEdge> {
    let boundary = mesh.boundary(name).unwrap_or_else(|| panic!("boundary {name} present"));
    mesh.boundary_edges.iter().filter(move |e| e.boundary == boundary)
}

fn edge(a: u32, b: u32, boundary: u32) -> BoundaryEdge {
    BoundaryEdge { nodes: [a, b], boundary }
}

fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

// ---------------------------------------------------------------------------------------------
// Valid meshes.

#[test]
fn square_is_read_exactly() {
    let mesh = read_msh(&mesh_file("square.msh")).expect("square.msh reads");
    let expected = Mesh {
        nodes: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]],
        // Element 7 is clockwise in the file and comes out reoriented.
        triangles: vec![[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]],
        boundary_edges: vec![edge(0, 1, 2), edge(1, 2, 1), edge(2, 3, 3), edge(3, 0, 0)],
        boundaries: names(&["Left", "Right", "Bottom", "Top"]),
    };
    assert_eq!(mesh, expected);
    assert_valid(&mesh, 1.0);
}

#[test]
fn square8_is_read_exactly() {
    // Tags 1 2 3 4 5 6 30 60 70 become nodes 0..9 in tag order, whatever the order of the blocks.
    let mesh = read_msh(&mesh_file("square8.msh")).expect("square8.msh reads");
    let expected = Mesh {
        nodes: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.0], [0.5, 1.0], [1.0, 0.5], [0.0, 0.5], [0.5, 0.5]],
        triangles: vec![[0, 4, 8], [0, 8, 7], [7, 8, 5], [7, 5, 3], [4, 1, 6], [4, 6, 8], [8, 6, 2], [8, 2, 5]],
        // Curve 7 has no physical group: its lines are no boundary. Reversed lines are turned.
        boundary_edges: vec![
            edge(0, 4, 2),
            edge(4, 1, 2),
            edge(1, 6, 1),
            edge(6, 2, 1),
            edge(2, 5, 3),
            edge(5, 3, 3),
            edge(3, 7, 0),
            edge(7, 0, 0),
        ],
        boundaries: names(&["Left", "Right", "Bottom", "Top"]),
    };
    assert_eq!(mesh, expected);
    assert_valid(&mesh, 1.0);
    for name in ["Left", "Right", "Bottom", "Top"] {
        assert_eq!(edges_of(&mesh, name).count(), 2, "{name}");
    }
}

#[test]
fn ascii_and_binary_give_identical_meshes() {
    for name in ["square.msh", "square8.msh", "hole_ascii.msh"] {
        let ascii = text(name);
        let from_ascii = read_msh(&mesh_file(name)).expect("ASCII mesh reads");
        for (size_t, big_endian) in [(8, false), (4, false), (8, true), (4, true)] {
            let file = format!("binary-{size_t}-{big_endian}-{name}");
            let from_binary = read_bytes(&file, &to_binary(&ascii, size_t, big_endian)).expect("binary mesh reads");
            assert_eq!(from_binary, from_ascii, "{name}, size_t {size_t}, big endian {big_endian}");
        }
    }
}

#[test]
fn gmsh_ascii_and_binary_files_agree() {
    // gmsh writes ASCII coordinates with 16 significant digits, one short of a round trip, so the
    // two files' coordinates differ in the last bit; the rest is identical.
    let ascii = read_msh(&mesh_file("hole_ascii.msh")).expect("gmsh ASCII mesh reads");
    let binary = read_msh(&mesh_file("hole_binary.msh")).expect("gmsh binary mesh reads");
    assert_eq!((&ascii.triangles, &ascii.boundary_edges, &ascii.boundaries), (&binary.triangles, &binary.boundary_edges, &binary.boundaries));
    assert_eq!(ascii.nodes.len(), binary.nodes.len());
    for (a, b) in ascii.nodes.iter().zip(&binary.nodes) {
        assert!((a[0] - b[0]).abs() <= 1e-15 && (a[1] - b[1]).abs() <= 1e-15, "{a:?} != {b:?}");
    }
    // The binary writer of these tests writes what gmsh writes, up to the coordinates (in $Entities
    // and $Nodes): same layout, and the same bytes elsewhere.
    let ours = to_binary(&text("hole_ascii.msh"), 8, false);
    let theirs = std::fs::read(mesh_file("hole_binary.msh")).expect("readable");
    assert_eq!(ours.len(), theirs.len());
    let markers = |file: &[u8]| {
        let find = |marker: &[u8]| file.windows(marker.len()).position(|w| w == marker).expect("section");
        [find(b"$Entities\n"), find(b"$EndEntities\n"), find(b"$Nodes\n"), find(b"$EndNodes\n")]
    };
    let [entities, end_entities, nodes, end_nodes] = markers(&ours);
    assert_eq!(markers(&theirs), [entities, end_entities, nodes, end_nodes]);
    for range in [0..entities, end_entities..nodes, end_nodes..ours.len()] {
        assert!(ours[range.clone()] == theirs[range.clone()], "bytes {range:?} differ");
    }
}

#[test]
fn gmsh_hole_mesh_counts_areas_and_boundaries() {
    let mesh = read_msh(&mesh_file("hole_binary.msh")).expect("gmsh mesh reads");
    assert_eq!(mesh.boundaries, names(&["Bottom", "Right", "Top", "Left", "Cylinder"]));
    assert_eq!(mesh.nodes.len(), 394);
    assert_eq!(mesh.triangles.len(), 700);
    assert_eq!(mesh.boundary_edges.len(), 88);
    let counts: Vec<usize> = mesh.boundaries.iter().map(|name| edges_of(&mesh, name).count()).collect();
    assert_eq!(counts, [20, 10, 20, 10, 28]);
    // Boundary nodes on their lines and on the circle.
    let on = |name: &str, test: &dyn Fn([f64; 2]) -> bool| {
        let boundary = mesh.boundary(name).expect("boundary");
        assert!(mesh.boundary_nodes(boundary).iter().all(|&n| test(mesh.nodes[n as usize])), "{name}");
    };
    on("Left", &|x| x[0] == 0.0);
    on("Right", &|x| x[0] == 2.0);
    on("Bottom", &|x| x[1] == 0.0);
    on("Top", &|x| x[1] == 1.0);
    on("Cylinder", &|x| ((x[0] - 0.5).hypot(x[1] - 0.5) - 0.2).abs() < 1e-12);
    // Domain: the rectangle less the polygon inscribed in the circle.
    let mut hole: Vec<[f64; 2]> =
        mesh.boundary_nodes(mesh.boundary("Cylinder").expect("boundary")).iter().map(|&n| mesh.nodes[n as usize]).collect();
    let angle = |x: &[f64; 2]| (x[1] - 0.5).atan2(x[0] - 0.5);
    hole.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
    let polygon: f64 = (0..hole.len())
        .map(|i| {
            let (a, b) = (hole[i], hole[(i + 1) % hole.len()]);
            0.5 * (a[0] * b[1] - a[1] * b[0])
        })
        .sum();
    assert!((polygon - std::f64::consts::PI * 0.04).abs() < 2e-3, "hole area {polygon}");
    assert_valid(&mesh, 2.0 - polygon);
}

// ---------------------------------------------------------------------------------------------
// Errors: one test per kind, checking what the message says.

#[test]
fn unreadable_file() {
    let path = mesh_file("no-such-mesh.msh");
    let error = read_msh(&path).expect_err("missing file");
    assert!(matches!(error, MeshError::Io { .. }));
    assert_contains(&error.to_string(), &["cannot read mesh file", &path.display().to_string()]);
}

#[test]
fn other_versions_are_refused_with_the_version_found() {
    for version in ["2.2", "4.0", "4"] {
        let (error, message) = failure(&format!("version-{version}.msh"), edit(&text("square.msh"), "4.1 0 8", &format!("{version} 0 8")).as_bytes());
        assert!(matches!(error, MeshError::Version { .. }), "{message}");
        assert_contains(&message, &[&format!("version {version} "), "expected version 4.1"]);
    }
    let (_, message) = failure("not-msh.msh", b"solid cube\nfacet normal 0 0 1\n");
    assert_contains(&message, &["expected $MeshFormat", "\"solid\"", "line 1"]);
}

const SQUARE_TRIANGLES: &str = "5 8 1 8\n";
const SQUARE_TRIANGLE_BLOCK: &str = "2 1 2 4\n5 1 2 5\n6 2 3 5\n7 3 5 4\n8 4 1 5\n";

#[test]
fn quadrangles_and_second_order_triangles_are_refused_by_type() {
    let square = text("square.msh");
    let quads = edit(&edit(&square, SQUARE_TRIANGLE_BLOCK, "2 1 3 1\n5 1 2 3 4\n"), SQUARE_TRIANGLES, "5 5 1 5\n");
    let (error, message) = failure("quadrangles.msh", quads.as_bytes());
    assert!(matches!(error, MeshError::UnsupportedElement { element_type: 3, .. }), "{message}");
    assert_contains(&message, &["element 5", "type 3 (Quadrilateral 4)", "surface 1", "\"fluid\"", "expected type 2"]);
    // The binary file says the same.
    let (_, binary) = failure("quadrangles-binary.msh", &to_binary(&quads, 8, false));
    assert_contains(&binary, &["type 3 (Quadrilateral 4)"]);

    let second_order = edit(&edit(&square, SQUARE_TRIANGLE_BLOCK, "2 1 9 1\n5 1 2 3 5 5 5\n"), SQUARE_TRIANGLES, "5 5 1 5\n");
    let (_, message) = failure("triangle6.msh", second_order.as_bytes());
    assert_contains(&message, &["type 9 (Triangle 6)", "expected type 2"]);

    let quadratic_lines = edit(&square, "1 2 1 1\n2 2 3\n", "1 2 8 1\n2 2 3 5\n");
    let (_, message) = failure("line3.msh", quadratic_lines.as_bytes());
    assert_contains(&message, &["type 8 (Line 3)", "curve 2", "\"Right\"", "expected type 1"]);
}

#[test]
fn missing_physical_names_are_refused() {
    let square = text("square.msh");
    let start = square.find("$PhysicalNames").expect("section");
    let end = square.find("$Entities").expect("section");
    let without = format!("{}{}", &square[..start], &square[end..]);
    let (error, message) = failure("no-physical-names.msh", without.as_bytes());
    assert!(matches!(error, MeshError::MissingPhysicalNames { .. }), "{message}");
    assert_contains(&message, &["no $PhysicalNames section"]);

    let unnamed_curve = edit(&edit(&square, "1 4 \"Top\"\n", ""), "$PhysicalNames\n5\n", "$PhysicalNames\n4\n");
    let (error, message) = failure("unnamed-curve.msh", unnamed_curve.as_bytes());
    assert!(matches!(error, MeshError::UnnamedPhysicalGroup { dim: 1, tag: 4, .. }), "{message}");
    assert_contains(&message, &["1D physical group 4", "curve 3", "has no name"]);

    let unnamed_surface = edit(&square, "2 1 \"fluid\"", "2 1 \"\"");
    let (_, message) = failure("unnamed-surface.msh", unnamed_surface.as_bytes());
    assert_contains(&message, &["2D physical group 1", "surface 1", "has no name"]);
}

#[test]
fn no_domain_is_refused() {
    let square = text("square.msh");
    let no_group = edit(&square, "1 0 0 0 1 1 0 1 1 4 1 2 3 4", "1 0 0 0 1 1 0 0 4 1 2 3 4");
    let no_group = edit(&edit(&no_group, "2 1 \"fluid\"\n", ""), "$PhysicalNames\n5\n", "$PhysicalNames\n4\n");
    let (error, message) = failure("no-domain.msh", no_group.as_bytes());
    assert!(matches!(error, MeshError::NoDomain { .. }), "{message}");
    assert_contains(&message, &["no fluid domain", "found no 2D physical group"]);

    // A 2D physical name that no surface uses is no domain either.
    let unused_name = edit(&square, "1 0 0 0 1 1 0 1 1 4 1 2 3 4", "1 0 0 0 1 1 0 0 4 1 2 3 4");
    let (_, message) = failure("unused-domain-name.msh", unused_name.as_bytes());
    assert_contains(&message, &["no fluid domain", "\"fluid\"", "no surface in them"]);

    // A domain without triangles.
    let empty = edit(&edit(&square, SQUARE_TRIANGLE_BLOCK, ""), "5 8 1 8\n", "4 4 1 4\n");
    let empty = edit(&empty, "2 1 0 1\n5\n0.5 0.5 0\n", "");
    let empty = edit(&empty, "5 5 1 5\n", "4 4 1 4\n");
    let (_, message) = failure("no-triangles.msh", empty.as_bytes());
    assert_contains(&message, &["no fluid domain", "without any triangle"]);
}

#[test]
fn boundary_elements_off_the_domain_are_refused() {
    let square = text("square.msh");
    // A line from node 2 to a node 6 outside the square.
    let outside = edit(&square, "$Nodes\n5 5 1 5\n", "$Nodes\n6 6 1 6\n1 2 0 1\n6\n2 0 0\n");
    let outside = edit(&edit(&outside, "1 2 1 1\n2 2 3\n", "1 2 1 2\n2 2 3\n9 3 6\n"), SQUARE_TRIANGLES, "5 9 1 9\n");
    let (error, message) = failure("boundary-outside.msh", outside.as_bytes());
    assert!(matches!(error, MeshError::BoundaryOffDomain { element: 9, .. }), "{message}");
    assert_contains(&message, &["boundary element 9", "\"Right\"", "nodes 3 and 6", "node 6 belongs to no domain triangle"]);

    // A line across the square: both nodes are vertices, but the line is no triangle edge.
    let across = edit(&edit(&square, "1 2 1 1\n2 2 3\n", "1 2 1 2\n2 2 3\n9 1 3\n"), SQUARE_TRIANGLES, "5 9 1 9\n");
    let (_, message) = failure("boundary-across.msh", across.as_bytes());
    assert_contains(&message, &["boundary element 9", "nodes 1 and 3 are joined by no triangle edge"]);
}

#[test]
fn degenerate_triangles_are_refused_by_element_tag() {
    let square = text("square.msh");
    for (name, centre) in [("flat", "0.5 0 0"), ("nearly-flat", "0.5 1e-13 0")] {
        let (error, message) = failure(&format!("degenerate-{name}.msh"), edit(&square, "0.5 0.5 0", centre).as_bytes());
        assert!(matches!(error, MeshError::DegenerateTriangle { element: 5, .. }), "{message}");
        assert_contains(&message, &["triangle element 5 is degenerate", "1e-12 h²"]);
    }
    // Thin but not degenerate.
    let thin = edit(&square, "0.5 0.5 0", "0.5 1e-9 0");
    let mesh = read_bytes("thin.msh", thin.as_bytes()).expect("a thin triangle is fine");
    assert_valid(&mesh, 1.0);
}

#[test]
fn unreferenced_nodes_are_refused_with_tag_and_count() {
    let square = text("square.msh");
    let one = edit(&edit(&square, "2 1 0 1\n5\n0.5 0.5 0\n", "2 1 0 2\n5\n9\n0.5 0.5 0\n0.25 0.25 0\n"), "5 5 1 5\n", "5 6 1 9\n");
    let (error, message) = failure("unreferenced-one.msh", one.as_bytes());
    assert!(matches!(error, MeshError::UnreferencedNodes { node: 9, count: 1, .. }), "{message}");
    assert_contains(&message, &["1 node(s) belong to no domain triangle", "node 9"]);

    // A node of a geometry point that no element uses counts too.
    let two = edit(&edit(&one, "5 6 1 9\n", "6 7 1 9\n"), "$EndNodes", "0 1 0 1\n7\n0.1 0 0\n$EndNodes");
    let (_, message) = failure("unreferenced-two.msh", two.as_bytes());
    assert_contains(&message, &["2 node(s)", "the first being node 7"]);
}

#[test]
fn other_inconsistencies_are_refused() {
    let square = text("square.msh");
    let cases = [
        ("unknown-node", edit(&square, "8 4 1 5\n", "8 4 1 42\n"), vec!["element 8 refers to node 42"]),
        ("duplicate-node", edit(&square, "0 4 0 1\n4\n", "0 4 0 1\n3\n"), vec!["defines node 3 twice"]),
        ("unknown-entity", edit(&square, "2 1 2 4\n", "2 5 2 4\n"), vec!["line 52", "surface 5", "$Entities"]),
        ("non-planar", edit(&square, "0.5 0.5 0", "0.5 0.5 0.1"), vec!["node 5 has z = 0.1", "planar"]),
        ("tetrahedra", edit(&edit(&square, SQUARE_TRIANGLE_BLOCK, "3 1 4 1\n5 1 2 3 5\n"), SQUARE_TRIANGLES, "5 5 1 8\n"), vec!["volume 1", "type 4 (Tetrahedron 4)"]),
    ];
    assert_failures(cases);
    // A meshed surface outside every physical group.
    let loose = edit(&square, "2 1 0 1\n5\n0.5 0.5 0\n", "2 1 0 2\n5\n6\n0.5 0.5 0\n2 2 0\n");
    let loose = edit(&loose, "5 5 1 5\n", "5 6 1 6\n");
    let loose = edit(&edit(&loose, "4 4 1 0\n", "4 4 2 0\n"), "$EndEntities", "2 1 1 0 2 2 0 0 0\n$EndEntities");
    let loose = edit(&edit(&loose, "5 8 1 8\n", "6 9 1 9\n"), "$EndElements", "2 2 2 1\n9 2 6 3\n$EndElements");
    let (error, message) = failure("unassigned-surface.msh", loose.as_bytes());
    assert!(matches!(error, MeshError::UnassignedSurface { entity: 2, count: 1, .. }), "{message}");
    assert_contains(&message, &["surface 2 holds 1 element(s) but belongs to no 2D physical group"]);
}

#[test]
fn ascii_syntax_errors_name_section_and_line() {
    let square = text("square.msh");
    // Truncated inside $Elements.
    let cut = &square[..square.find("6 2 3 5").expect("element") + 5];
    let (error, message) = failure("truncated.msh", cut.as_bytes());
    assert!(matches!(error, MeshError::Syntax { .. }), "{message}");
    assert_contains(&message, &["$Elements section", &format!("line {}", last_line(cut)), "found end of file"]);

    assert_failures([
        // Malformed and non-finite numbers.
        ("malformed", edit(&square, "0.5 0.5 0", "0.5 0.5x 0"), vec!["$Nodes section, line 40", "y coordinate", "found \"0.5x\""]),
        ("nan", edit(&square, "0.5 0.5 0", "0.5 nan 0"), vec!["$Nodes section, line 40", "finite number", "found \"nan\""]),
        ("negative-count", edit(&square, "2 1 0 1\n5\n", "2 1 0 -1\n5\n"), vec!["$Nodes section, line 38", "number of nodes in the block (an unsigned integer)", "\"-1\""]),
        ("bad-name", edit(&square, "\"Top\"", "\"Top"), vec!["$PhysicalNames section, line 9", "closing double quote"]),
        ("bad-count", edit(&square, "5 8 1 8\n", "5 9 1 8\n"), vec!["$Elements section", "9 elements, as the section header announces", "found 8 elements"]),
        // Missing end markers.
        ("no-end-nodes", edit(&square, "$EndNodes\n", ""), vec!["$Nodes section, line 41", "expected $EndNodes", "found \"$Elements\""]),
        ("no-end-elements", edit(&square, "$EndElements\n", ""), vec!["$Elements section", "expected $EndElements, found end of file"]),
        ("no-end-comments", edit(&text("square8.msh"), "$EndComments\n", ""), vec!["$Comments section, line 4", "expected $EndComments", "found end of file"]),
        ("no-end-format", edit(&square, "$EndMeshFormat\n", ""), vec!["$MeshFormat section, line 3", "expected $EndMeshFormat", "\"$PhysicalNames\""]),
    ]);
}

#[test]
fn binary_syntax_errors_name_section_and_byte_offset() {
    let square = text("square.msh");
    let binary = to_binary(&square, 8, false);
    let nodes = binary.windows(7).position(|w| w == b"$Nodes\n").expect("section") + 7;
    let (error, message) = failure("binary-truncated.msh", &binary[..nodes + 50]);
    assert!(matches!(error, MeshError::Syntax { .. }), "{message}");
    assert_contains(&message, &["$Nodes section", &format!("byte offset {}", nodes + 44), "end of file (only 6 bytes left)"]);

    // The endianness check integer.
    let mut wrong = binary.clone();
    let check = wrong.windows(8).position(|w| w == b"4.1 1 8\n").expect("format line") + 8;
    wrong[check..check + 4].copy_from_slice(&7i32.to_le_bytes());
    let (_, message) = failure("binary-endianness.msh", &wrong);
    assert_contains(&message, &["$MeshFormat section", &format!("byte offset {check}"), "endianness check integer 1", "[07, 00, 00, 00]"]);
    let (_, message) = failure("binary-data-size.msh", &to_binary(&square, 8, false).replace_format("4.1 1 2\n"));
    assert_contains(&message, &["$MeshFormat section", "data size 4 or 8", "found 2"]);

    // A non-finite coordinate, at the byte offset of the first coordinate of the block of node 5.
    let nan = to_binary(&edit(&square, "0.5 0.5 0", "NaN 0.5 0"), 8, false);
    let centre = nan.windows(8).position(|w| w == f64::NAN.to_le_bytes()).expect("NaN written");
    let (_, message) = failure("binary-nan.msh", &nan);
    assert_contains(&message, &["$Nodes section", &format!("byte offset {centre}"), "x coordinate (a finite number), found NaN"]);

    // Missing end marker.
    let without = &binary[..binary.len() - "$EndElements\n".len()];
    let (_, message) = failure("binary-no-end.msh", without);
    assert_contains(&message, &["$Elements section", "byte offset", "expected $EndElements, found end of file"]);
}

trait ReplaceFormat {
    fn replace_format(self, line: &str) -> Vec<u8>;
}

impl ReplaceFormat for Vec<u8> {
    /// Replaces the binary format line `4.1 1 8\n` by `line`.
    fn replace_format(mut self, line: &str) -> Vec<u8> {
        let at = self.windows(8).position(|w| w == b"4.1 1 8\n").expect("format line");
        self.splice(at..at + 8, line.bytes());
        self
    }
}

// ---------------------------------------------------------------------------------------------
// Robustness.

#[test]
fn truncated_files_never_panic_and_fail() {
    let mut files: Vec<(String, Vec<u8>)> = ["square.msh", "square8.msh", "hole_ascii.msh", "hole_binary.msh"]
        .iter()
        .map(|name| (name.to_string(), std::fs::read(mesh_file(name)).expect("readable")))
        .collect();
    files.push(("square8-binary4be.msh".into(), to_binary(&text("square8.msh"), 4, true)));
    for (name, bytes) in &files {
        let complete = bytes.trim_ascii_end().len();
        for cut in (0..bytes.len()).step_by(37) {
            let result = read_bytes(&format!("cut-{name}"), &bytes[..cut]);
            if cut < complete {
                assert!(result.is_err(), "{name} cut at byte {cut} was read");
            }
        }
    }
}

#[test]
fn corrupted_files_never_panic() {
    // Deterministic pseudo-random byte changes; any result but a panic is fine.
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for name in ["square8.msh", "hole_binary.msh"] {
        let original = std::fs::read(mesh_file(name)).expect("readable");
        for round in 0..300 {
            let mut bytes = original.clone();
            for _ in 0..1 + round % 4 {
                let at = (next() % bytes.len() as u64) as usize;
                bytes[at] = match next() % 4 {
                    0 => b' ',
                    1 => b'\n',
                    2 => b'9',
                    _ => next() as u8,
                };
            }
            let _ = read_bytes(&format!("corrupt-{name}"), &bytes);
        }
    }
}
