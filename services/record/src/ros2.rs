//! ROS 2 message definitions (`ros2msg`) of rop's types, and why their CDR form is their bytes.
//!
//! A recorded CDR message is a ROS 2 message of the type `rop/msg/<Short>`: a
//! `rop/Header header` field (the sample's header: seq, tick, time_ns, source), then the
//! message's own fields in declaration order. Nested structs are further `rop/<Name>` types,
//! appended in the usual `====…` / `MSG: rop/<Name>` blocks; fixed-size arrays are
//! `float64[512]`, `rop/TrajPoint[512]` and so on (no length prefix in CDR). Nested types
//! are named `pkg/Type` both in fields and after `MSG:` (as rosbag2 writes them): Foxglove's
//! parser matches a qualified field type to a block name exactly, and the ROS 2 field
//! grammar (mcap-ros2-support's) refuses `pkg/msg/Type` in a field.
//!
//! The definition is derived from the type's serde form: a serializer run on the all-zero
//! value records every struct (by name), field (by name, in order), fixed array (length) and
//! primitive (kind and size). [`layout`] then walks it with the byte offsets a `#[repr(C)]`
//! padding-free (`Pod`) struct must have and checks two things: every primitive sits at an
//! offset that is a multiple of its size (what CDR's alignment, measured from the byte after
//! the 4-byte encapsulation header, asks for), and the fields add up to the type's size (so
//! nothing was skipped or renamed away). When both hold, XCDR1 little-endian serialization
//! of `{header, fields…}` is byte for byte `[0, 1, 0, 0]` + header bytes + payload bytes,
//! which is how the writer encodes it (a copy, no per-field work).

use std::fmt::Write as _;

use serde::Serialize;
use serde::ser::{self, Impossible};

/// The shape of a serialized value, as far as a `Pod` message can have one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Shape {
    /// A primitive: ROS 2 type name and size in bytes.
    Prim(&'static str, usize),
    /// A fixed-size array of `len` elements of one shape.
    Array(Box<Shape>, usize),
    /// A struct: its Rust name and its fields in order.
    Struct(&'static str, Vec<(&'static str, Shape)>),
}

impl Shape {
    /// Bytes the shape occupies when packed (no padding).
    pub fn size(&self) -> usize {
        match self {
            Self::Prim(_, s) => *s,
            Self::Array(e, n) => e.size() * n,
            Self::Struct(_, f) => f.iter().map(|(_, s)| s.size()).sum(),
        }
    }
}

/// Why a type has no ROS 2 definition whose CDR form is its bytes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ShapeError(pub String);

impl ser::Error for ShapeError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Self(msg.to_string())
    }
}

/// The shape of `v`'s serde form.
pub fn shape_of<T: Serialize>(v: &T) -> Result<Shape, ShapeError> {
    v.serialize(ShapeSer)
}

struct ShapeSer;

fn unsupported<T>(what: &str) -> Result<T, ShapeError> {
    Err(ShapeError(format!(
        "{what} has no fixed-size ROS 2 form (only structs, fixed arrays and numbers)"
    )))
}

impl ser::Serializer for ShapeSer {
    type Ok = Shape;
    type Error = ShapeError;
    type SerializeSeq = Elems;
    type SerializeTuple = Elems;
    type SerializeTupleStruct = Elems;
    type SerializeTupleVariant = Impossible<Shape, ShapeError>;
    type SerializeMap = Impossible<Shape, ShapeError>;
    type SerializeStruct = Fields;
    type SerializeStructVariant = Impossible<Shape, ShapeError>;

    fn serialize_bool(self, _: bool) -> Result<Shape, ShapeError> {
        unsupported("bool")
    }
    fn serialize_i8(self, _: i8) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("int8", 1))
    }
    fn serialize_i16(self, _: i16) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("int16", 2))
    }
    fn serialize_i32(self, _: i32) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("int32", 4))
    }
    fn serialize_i64(self, _: i64) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("int64", 8))
    }
    fn serialize_u8(self, _: u8) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("uint8", 1))
    }
    fn serialize_u16(self, _: u16) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("uint16", 2))
    }
    fn serialize_u32(self, _: u32) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("uint32", 4))
    }
    fn serialize_u64(self, _: u64) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("uint64", 8))
    }
    fn serialize_f32(self, _: f32) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("float32", 4))
    }
    fn serialize_f64(self, _: f64) -> Result<Shape, ShapeError> {
        Ok(Shape::Prim("float64", 8))
    }
    fn serialize_char(self, _: char) -> Result<Shape, ShapeError> {
        unsupported("char")
    }
    fn serialize_str(self, _: &str) -> Result<Shape, ShapeError> {
        unsupported("a string")
    }
    fn serialize_bytes(self, _: &[u8]) -> Result<Shape, ShapeError> {
        unsupported("a byte string")
    }
    fn serialize_none(self) -> Result<Shape, ShapeError> {
        unsupported("an option")
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _: &T) -> Result<Shape, ShapeError> {
        unsupported("an option")
    }
    fn serialize_unit(self) -> Result<Shape, ShapeError> {
        unsupported("()")
    }
    fn serialize_unit_struct(self, name: &'static str) -> Result<Shape, ShapeError> {
        unsupported(name)
    }
    fn serialize_unit_variant(
        self,
        name: &'static str,
        _: u32,
        _: &'static str,
    ) -> Result<Shape, ShapeError> {
        unsupported(name)
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _: &'static str,
        value: &T,
    ) -> Result<Shape, ShapeError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        name: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<Shape, ShapeError> {
        unsupported(name)
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<Elems, ShapeError> {
        match len {
            Some(n) => Ok(Elems::new(n)),
            None => unsupported("a sequence of unknown length"),
        }
    }
    fn serialize_tuple(self, len: usize) -> Result<Elems, ShapeError> {
        Ok(Elems::new(len))
    }
    fn serialize_tuple_struct(self, _: &'static str, len: usize) -> Result<Elems, ShapeError> {
        Ok(Elems::new(len))
    }
    fn serialize_tuple_variant(
        self,
        name: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, ShapeError> {
        unsupported(name)
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, ShapeError> {
        unsupported("a map")
    }
    fn serialize_struct(self, name: &'static str, len: usize) -> Result<Fields, ShapeError> {
        Ok(Fields {
            name,
            fields: Vec::with_capacity(len),
        })
    }
    fn serialize_struct_variant(
        self,
        name: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, ShapeError> {
        unsupported(name)
    }
}

struct Elems {
    len: usize,
    first: Option<Shape>,
    seen: usize,
}

impl Elems {
    fn new(len: usize) -> Self {
        Self {
            len,
            first: None,
            seen: 0,
        }
    }
    fn push<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        let s = v.serialize(ShapeSer)?;
        match &self.first {
            None => self.first = Some(s),
            Some(f) if *f == s => {}
            Some(f) => {
                return Err(ShapeError(format!(
                    "array elements differ in shape ({f:?} and {s:?})"
                )));
            }
        }
        self.seen += 1;
        Ok(())
    }
    fn finish(self) -> Result<Shape, ShapeError> {
        match self.first {
            Some(f) if self.seen == self.len => Ok(Shape::Array(Box::new(f), self.len)),
            _ => unsupported("an empty or short array"),
        }
    }
}

impl ser::SerializeSeq for Elems {
    type Ok = Shape;
    type Error = ShapeError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        self.push(v)
    }
    fn end(self) -> Result<Shape, ShapeError> {
        self.finish()
    }
}

impl ser::SerializeTuple for Elems {
    type Ok = Shape;
    type Error = ShapeError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        self.push(v)
    }
    fn end(self) -> Result<Shape, ShapeError> {
        self.finish()
    }
}

impl ser::SerializeTupleStruct for Elems {
    type Ok = Shape;
    type Error = ShapeError;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), ShapeError> {
        self.push(v)
    }
    fn end(self) -> Result<Shape, ShapeError> {
        self.finish()
    }
}

struct Fields {
    name: &'static str,
    fields: Vec<(&'static str, Shape)>,
}

impl ser::SerializeStruct for Fields {
    type Ok = Shape;
    type Error = ShapeError;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), ShapeError> {
        self.fields.push((key, v.serialize(ShapeSer)?));
        Ok(())
    }
    fn end(self) -> Result<Shape, ShapeError> {
        Ok(Shape::Struct(self.name, self.fields))
    }
}

/// Checks the CDR claim on a shape laid out from byte `offset` (relative to the byte after
/// the encapsulation header); returns the offset after it.
fn check_aligned(s: &Shape, offset: usize, path: &str) -> Result<usize, ShapeError> {
    match s {
        Shape::Prim(t, size) => {
            if !offset.is_multiple_of(*size) {
                return Err(ShapeError(format!(
                    "field {path} ({t}) sits at offset {offset}, not a multiple of {size}: \
                     its CDR form would be padded"
                )));
            }
            Ok(offset + size)
        }
        Shape::Array(e, n) => {
            let mut o = offset;
            // Every element has the same shape and size; checking the first two covers all
            // (the offsets then repeat with the element size as period).
            for i in 0..(*n).min(2) {
                o = check_aligned(e, o, &format!("{path}[{i}]"))?;
            }
            Ok(offset + e.size() * n)
        }
        Shape::Struct(_, f) => {
            let mut o = offset;
            for (name, fs) in f {
                o = check_aligned(fs, o, &format!("{path}.{name}"))?;
            }
            Ok(o)
        }
    }
}

/// The `rop/msg/<name>` of a rop type name (`rop.ExtMan0.v1` → `ExtMan0`).
pub fn short_name(type_name: &str) -> &str {
    let s = type_name.strip_prefix("rop.").unwrap_or(type_name);
    s.split('.').next().unwrap_or(s)
}

/// The `rop/msg/<Short>` schema name of a rop type.
pub fn schema_name(type_name: &str) -> String {
    format!("rop/msg/{}", short_name(type_name))
}

/// The recorded sample of a message of shape `payload` (a struct) after `header`, checked:
/// the root struct's fields are `header` and then the payload's fields.
pub fn layout(
    type_name: &str,
    size: usize,
    header: &Shape,
    payload: &Shape,
) -> Result<Shape, ShapeError> {
    let Shape::Struct(_, fields) = payload else {
        return Err(ShapeError(format!("{type_name} is not a struct")));
    };
    if fields.iter().any(|(n, _)| *n == "header") {
        return Err(ShapeError(format!(
            "{type_name} has a field named header, which the recorded sample uses"
        )));
    }
    if payload.size() != size {
        return Err(ShapeError(format!(
            "{type_name}'s fields add up to {} bytes, the type has {size}",
            payload.size()
        )));
    }
    let mut all = vec![("header", header.clone())];
    all.extend(fields.iter().cloned());
    let root = Shape::Struct("", all);
    check_aligned(&root, 0, short_name(type_name))?;
    Ok(root)
}

fn ros_type(s: &Shape) -> String {
    match s {
        Shape::Prim(t, _) => (*t).to_owned(),
        Shape::Array(e, n) => format!("{}[{n}]", ros_type(e)),
        Shape::Struct(name, _) => format!("rop/{name}"),
    }
}

fn nested<'a>(s: &'a Shape, out: &mut Vec<&'a Shape>) {
    match s {
        Shape::Prim(..) => {}
        Shape::Array(e, _) => nested(e, out),
        Shape::Struct(name, fields) => {
            if !name.is_empty()
                && !out
                    .iter()
                    .any(|o| matches!(o, Shape::Struct(n, _) if n == name))
            {
                out.push(s);
            }
            for (_, f) in fields {
                nested(f, out);
            }
        }
    }
}

fn fields_text(fields: &[(&'static str, Shape)], out: &mut String) {
    for (name, s) in fields {
        let _ = writeln!(out, "{} {name}", ros_type(s));
    }
}

/// The ROS 2 message definition (`ros2msg` schema text) of a checked root from [`layout`].
pub fn definition(type_name: &str, root: &Shape) -> String {
    let mut out = format!(
        "# {type_name}: a rop sample (its header, then the message's fields), CDR little endian\n"
    );
    let Shape::Struct(_, fields) = root else {
        return out;
    };
    fields_text(fields, &mut out);
    let mut types = Vec::new();
    for (_, f) in fields {
        nested(f, &mut types);
    }
    for t in types {
        if let Shape::Struct(name, f) = t {
            out.push_str(
                "================================================================================\n",
            );
            let _ = writeln!(out, "MSG: rop/{name}");
            fields_text(f, &mut out);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use rand::{Rng, SeedableRng};
    use serde_json::{Map, Value};

    use super::*;
    use crate::codec::{CDR_LE, Codec, Encoding};
    use rop_contracts::msg::{self, Header, Message, TypeVisitor};

    /// A CDR decoder driven only by the schema text (the way ROS 2 readers do it): it knows
    /// nothing of the Rust types, their offsets or the byte-copy encoding.
    struct TextDecoder {
        types: HashMap<String, Vec<(String, Option<usize>, String)>>,
    }

    impl TextDecoder {
        fn new(text: &str) -> Self {
            let mut types = HashMap::new();
            let mut name = String::new();
            let mut fields = Vec::new();
            for line in text.lines() {
                let line = line.split('#').next().unwrap_or("").trim();
                if line.is_empty() {
                    continue;
                }
                if line.starts_with("===") {
                    types.insert(std::mem::take(&mut name), std::mem::take(&mut fields));
                    continue;
                }
                if let Some(n) = line.strip_prefix("MSG: ") {
                    name = n.trim().to_owned();
                    continue;
                }
                let (ty, field) = line.split_once(' ').expect("type and name");
                let (base, len) = match ty.split_once('[') {
                    Some((b, n)) => (
                        b.to_owned(),
                        Some(n.trim_end_matches(']').parse().expect("fixed length")),
                    ),
                    None => (ty.to_owned(), None),
                };
                fields.push((base, len, field.trim().to_owned()));
            }
            types.insert(name, fields);
            Self { types }
        }

        fn prim(data: &[u8], pos: &mut usize, ty: &str) -> Value {
            let size = match ty {
                "uint8" | "int8" => 1,
                "uint16" | "int16" => 2,
                "uint32" | "int32" | "float32" => 4,
                "uint64" | "int64" | "float64" => 8,
                other => panic!("primitive {other}"),
            };
            // CDR: align to the size, measured from the byte after the encapsulation header.
            let rel = *pos - CDR_LE.len();
            *pos += (size - rel % size) % size;
            let b = &data[*pos..*pos + size];
            *pos += size;
            let mut a = [0u8; 8];
            a[..size].copy_from_slice(b);
            let u = u64::from_le_bytes(a);
            match ty {
                "float64" => serde_json::Number::from_f64(f64::from_bits(u))
                    .map_or(Value::Null, Value::Number),
                "float32" => serde_json::Number::from_f64(f64::from(f32::from_bits(u as u32)))
                    .map_or(Value::Null, Value::Number),
                "int8" => Value::from(u as u8 as i8),
                "int16" => Value::from(u as u16 as i16),
                "int32" => Value::from(u as u32 as i32),
                "int64" => Value::from(u as i64),
                _ => Value::from(u),
            }
        }

        fn one(&self, data: &[u8], pos: &mut usize, ty: &str) -> Value {
            match self.types.get(ty) {
                Some(_) => self.object(data, pos, ty),
                None => Self::prim(data, pos, ty),
            }
        }

        fn object(&self, data: &[u8], pos: &mut usize, ty: &str) -> Value {
            let mut m = Map::new();
            for (base, len, name) in &self.types[ty] {
                let v = match len {
                    Some(n) => Value::Array((0..*n).map(|_| self.one(data, pos, base)).collect()),
                    None => self.one(data, pos, base),
                };
                m.insert(name.clone(), v);
            }
            Value::Object(m)
        }

        fn decode(&self, data: &[u8]) -> Value {
            assert_eq!(data[..4], CDR_LE, "encapsulation header");
            let mut pos = 4;
            let v = self.object(data, &mut pos, "");
            assert_eq!(pos, data.len(), "every byte decoded");
            v
        }
    }

    struct Check(u64);
    impl TypeVisitor for Check {
        type Out = ();
        fn visit<T: Message>(self) {
            let codec = Codec::by_name(T::TYPE_NAME).expect("codec");
            let text = codec.ros2msg().expect("a CDR-able type");
            let dec = TextDecoder::new(&text);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.0);
            for _ in 0..20 {
                let mut bytes = vec![0u8; std::mem::size_of::<T>()];
                rng.fill_bytes(&mut bytes);
                let v: T = bytemuck::pod_read_unaligned(&bytes);
                let h = Header {
                    seq: rng.next_u64(),
                    tick: rng.next_u64(),
                    time_ns: rng.next_u64(),
                    source: rng.next_u64(),
                };
                let mut out = Vec::new();
                codec
                    .encode_as(Encoding::Cdr, &h, &bytes, &mut out)
                    .expect("encode");
                let mut want = serde_json::to_value(v).expect("json");
                want.as_object_mut()
                    .expect("object")
                    .insert("header".into(), serde_json::to_value(h).expect("json"));
                assert_eq!(dec.decode(&out), want, "{}", T::TYPE_NAME);
                let (h2, raw) = codec.decode("cdr", &out).expect("decode");
                assert_eq!((h2, raw), (h, bytes));
            }
        }
    }

    #[test]
    fn every_type_decodes_field_by_field_from_its_definition() {
        for (i, (name, _)) in msg::ALL_TYPES.iter().enumerate() {
            if *name == Header::TYPE_NAME {
                continue;
            }
            msg::visit_type(name, Check(i as u64)).expect("dispatched");
        }
    }

    #[test]
    fn definitions_look_like_ros2() {
        let c = Codec::by_name("PlannedSegment").expect("codec");
        let t = c.ros2msg().expect("definition");
        assert!(t.starts_with("# rop.PlannedSegment.v1"), "{t}");
        assert!(
            t.contains("\nrop/Header header\nuint64 request_id\n"),
            "{t}"
        );
        assert!(t.contains("\nrop/TrajPoint[512] points\n"), "{t}");
        assert!(
            t.contains("\n=====================================================================")
        );
        assert!(t.contains("\nMSG: rop/TrajPoint\nfloat64 t_s\n"), "{t}");
        assert!(
            t.contains("\nMSG: rop/Header\nuint64 seq\nuint64 tick\n"),
            "{t}"
        );
        assert_eq!(
            schema_name("rop.PlannedSegment.v1"),
            "rop/msg/PlannedSegment"
        );
        let h = Codec::by_name("Heartbeat")
            .expect("codec")
            .ros2msg()
            .expect("definition");
        assert!(h.contains("\nuint8[32] name\n"), "{h}");
    }

    #[test]
    fn padding_and_unsized_fields_are_refused() {
        let header = shape_of(&Header::default()).expect("header");
        // A u32 then an f64: the f64 would sit at offset 36 after the header, not 8-aligned.
        let bad = Shape::Struct(
            "Bad",
            vec![
                ("a", Shape::Prim("uint32", 4)),
                ("b", Shape::Prim("float64", 8)),
            ],
        );
        let e = layout("rop.Bad.v1", 12, &header, &bad).expect_err("misaligned");
        assert!(e.0.contains("offset"), "{e}");
        let e = layout("rop.Bad.v1", 16, &header, &bad).expect_err("size");
        assert!(e.0.contains("add up"), "{e}");
        assert!(shape_of(&"text").is_err());
        assert!(shape_of(&vec![1u8]).is_ok(), "a sized seq is an array");
        assert!(shape_of(&Vec::<u8>::new()).is_err(), "an empty one is not");
    }
}
