//! Where a replayed message first differs from the recorded one, for `coupler replay --check`:
//! decodes the payloads that [`crate::record`] encodes, naming the element and the field from the
//! layout the log's channel schema carries (`grainflow-layout-json`).

use crate::protocol::{bytes_of, Pod, Status, STATUS_DONE, STATUS_FAILED, STATUS_READY};
use crate::record::{Log, Topic};

/// A slice message's bytes as recorded: the header, then the elements.
pub fn slice_payload<H: Pod, T: Pod>(header: &H, items: &[T]) -> Vec<u8> {
    let mut bytes = bytes_of(std::slice::from_ref(header)).to_vec();
    bytes.extend_from_slice(bytes_of(items));
    bytes
}

/// Where two messages first differ.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Difference {
    /// The element of a slice message, `None` in its header (or a fixed message).
    pub element: Option<usize>,
    /// The field's name (with its component, `position[1]`), or `byte N`, or `payload length`.
    pub field: String,
    /// The recorded value, shown.
    pub recorded: String,
    /// The replayed value, shown.
    pub replayed: String,
}

/// A status: the fields that do not depend on the process (not `pid`, not the text).
pub fn status_difference(recorded: &Status, replayed: &Status) -> Option<Difference> {
    let kind = |k: u32| {
        let name = match k {
            STATUS_READY => "READY",
            STATUS_DONE => "DONE",
            STATUS_FAILED => "FAILED",
            _ => "unknown",
        };
        format!("{k} ({name})")
    };
    let fields = [
        ("protocol_version", recorded.protocol_version.to_string(), replayed.protocol_version.to_string()),
        ("role", recorded.role.to_string(), replayed.role.to_string()),
        ("kind", kind(recorded.kind), kind(replayed.kind)),
        ("step", recorded.step.to_string(), replayed.step.to_string()),
        ("disk_count", recorded.disk_count.to_string(), replayed.disk_count.to_string()),
        ("node_count", recorded.node_count.to_string(), replayed.node_count.to_string()),
    ];
    fields.into_iter().find(|(_, a, b)| a != b).map(|(field, recorded, replayed)| Difference { element: None, field: field.into(), recorded, replayed })
}

/// The scalar types of the schema's fields.
#[derive(Clone, Copy, Debug)]
enum Scalar {
    F64,
    U64,
    U32,
    U8,
}

impl Scalar {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "f64" => Scalar::F64,
            "u64" => Scalar::U64,
            "u32" => Scalar::U32,
            "u8" => Scalar::U8,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::F64 | Scalar::U64 => 8,
            Scalar::U32 => 4,
            Scalar::U8 => 1,
        }
    }

    /// The value at the start of `bytes` (machine byte order, as recorded).
    fn show(self, bytes: &[u8]) -> String {
        let word = |n: usize| bytes.get(..n).map(|b| b.to_vec());
        match (self, word(self.size())) {
            (Scalar::F64, Some(b)) => {
                let bits = u64::from_ne_bytes(b.try_into().unwrap_or_default());
                format!("{:?} (bits {bits:#018x})", f64::from_bits(bits))
            }
            (Scalar::U64, Some(b)) => u64::from_ne_bytes(b.try_into().unwrap_or_default()).to_string(),
            (Scalar::U32, Some(b)) => u32::from_ne_bytes(b.try_into().unwrap_or_default()).to_string(),
            (Scalar::U8, Some(b)) => b[0].to_string(),
            (_, None) => "(missing)".into(),
        }
    }
}

/// One field of a struct: `scalar[len]` at `offset`.
#[derive(Debug)]
struct FieldSpec {
    name: String,
    scalar: Scalar,
    len: usize,
    offset: usize,
}

#[derive(Debug)]
struct StructSpec {
    size: usize,
    fields: Vec<FieldSpec>,
}

/// A topic's payload layout, read from its channel's schema in the log (`grainflow-layout-json`,
/// generated from the structs with `offset_of!`).
#[derive(Debug)]
pub struct TopicLayout {
    header: StructSpec,
    element: Option<StructSpec>,
}

impl TopicLayout {
    /// The layout in the schema of `topic`'s channel, if the log has one that parses.
    pub fn of(log: &Log, topic: Topic) -> Option<Self> {
        let schema = log.channel(topic)?.schema.as_ref()?;
        let doc: serde_json::Value = serde_json::from_slice(&schema.data).ok()?;
        let spec = |v: &serde_json::Value| -> Option<StructSpec> {
            let size = v.get("size")?.as_u64()? as usize;
            let fields = v
                .get("fields")?
                .as_array()?
                .iter()
                .map(|f| {
                    let ty = f.get("type")?.as_str()?;
                    let (scalar, len) = match ty.split_once('[') {
                        Some((s, n)) => (s, n.strip_suffix(']')?.parse().ok()?),
                        None => (ty, 1),
                    };
                    Some(FieldSpec { name: f.get("name")?.as_str()?.to_owned(), scalar: Scalar::parse(scalar)?, len, offset: f.get("offset")?.as_u64()? as usize })
                })
                .collect::<Option<Vec<_>>>()?;
            Some(StructSpec { size, fields })
        };
        let element = match doc.get("element") {
            Some(e) => Some(spec(e)?),
            None => None,
        };
        Some(Self { header: spec(doc.get("header")?)?, element })
    }
}

/// The first byte where two payloads differ, named by element and field.
pub fn first_difference(layout: Option<&TopicLayout>, recorded: &[u8], replayed: &[u8]) -> Option<Difference> {
    let at = recorded.iter().zip(replayed).position(|(a, b)| a != b);
    let Some(at) = at else {
        return (recorded.len() != replayed.len()).then(|| Difference {
            element: None,
            field: "payload length".into(),
            recorded: format!("{} bytes", recorded.len()),
            replayed: format!("{} bytes", replayed.len()),
        });
    };
    let by_byte = |element: Option<usize>, offset: usize| Difference { element, field: format!("byte {offset}"), recorded: format!("{:#04x}", recorded[at]), replayed: format!("{:#04x}", replayed[at]) };
    let Some(layout) = layout else { return Some(by_byte(None, at)) };
    let (element, spec, base) = match &layout.element {
        Some(e) if at >= layout.header.size && e.size > 0 => {
            let i = (at - layout.header.size) / e.size;
            (Some(i), e, layout.header.size + i * e.size)
        }
        _ => (None, &layout.header, 0),
    };
    let offset = at - base;
    let Some(f) = spec.fields.iter().find(|f| offset >= f.offset && offset < f.offset + f.len * f.scalar.size()) else { return Some(by_byte(element, offset)) };
    let component = (offset - f.offset) / f.scalar.size();
    let start = base + f.offset + component * f.scalar.size();
    let field = if f.len > 1 { format!("{}[{component}]", f.name) } else { f.name.clone() };
    Some(Difference { element, field, recorded: f.scalar.show(&recorded[start..]), replayed: f.scalar.show(&replayed[start..]) })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Role;

    #[test]
    fn a_status_is_compared_without_its_pid_and_text() {
        let a = Status::new(Role::Granular, STATUS_READY, 0, "one");
        let mut b = Status::new(Role::Granular, STATUS_READY, 0, "another text");
        b.pid = a.pid + 1;
        assert!(status_difference(&a, &b).is_none());
        b.disk_count = 3;
        let d = status_difference(&a, &b).unwrap();
        assert_eq!((d.field.as_str(), d.recorded.as_str(), d.replayed.as_str()), ("disk_count", "0", "3"));
    }

    #[test]
    fn without_a_layout_the_first_differing_byte_or_the_length_is_named() {
        let recorded = slice_payload(&1.0f64, &[2.0f64, 3.0]);
        assert_eq!(recorded.len(), 24);
        assert!(first_difference(None, &recorded, &recorded).is_none());
        let replayed = slice_payload(&1.0f64, &[2.0f64, 3.5]);
        let d = first_difference(None, &recorded, &replayed).unwrap();
        assert_eq!((d.element, d.field.as_str()), (None, format!("byte {}", 16 + (0..8).find(|&k| recorded[16 + k] != replayed[16 + k]).unwrap()).as_str()));
        let shorter = slice_payload(&1.0f64, &[2.0f64]);
        let d = first_difference(None, &recorded, &shorter).unwrap();
        assert_eq!((d.field.as_str(), d.recorded.as_str(), d.replayed.as_str()), ("payload length", "24 bytes", "16 bytes"));
    }
}
