//! Per-type encoding of recorded samples: CDR (default) or JSON messages, their schemas, and
//! the exact bytes.
//!
//! [`Encoding::Cdr`] (MCAP `message_encoding = "cdr"`, schema encoding `ros2msg`): a
//! recorded message is a ROS 2 message `rop/msg/<Type>` whose fields are the sample header
//! and then the message's fields ([`super::ros2`] derives the definition and checks that the
//! XCDR1 little-endian form of every rop type is its bytes), so the encoding is the 4-byte
//! encapsulation header `00 01 00 00`, the 32 header bytes and the payload bytes: exact
//! (NaN included) and a copy per sample. Foxglove and the ROS 2 MCAP readers decode it
//! field by field.
//!
//! [`Encoding::Json`] (`--encoding json`): one JSON object per sample:
//! `{"header":{"seq":..,"tick":..,"time_ns":..,"source":..},"payload":{..},"raw":"<base64>"}`.
//! `payload` is the message as serde writes it (so Foxglove can plot every field); `raw` is
//! the payload's exact bytes in base64, because JSON cannot carry NaN or infinity (serde_json
//! writes them as `null`) and replay must be bit for bit. The JSON schema of each type is
//! derived from the serde form of its all-zero value: objects, fixed-length arrays, integers
//! and numbers, which is all a `Pod` message can hold.

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde_json::{Map, Value, json};

use rop_contracts::msg::{self, Header, Message, TypeVisitor};

/// Errors of encoding or decoding a recorded message.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The message is not valid JSON or lacks a field.
    #[error("malformed recorded message: {0}")]
    Malformed(String),
    /// The raw bytes do not have the type's size.
    #[error("raw payload has {found} bytes, type {type_name} has {expected}")]
    Size {
        /// Type name.
        type_name: &'static str,
        /// Its size.
        expected: usize,
        /// Size found.
        found: usize,
    },
    /// serde_json failed.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// The type has no ROS 2 definition whose CDR form is its bytes.
    #[error("type {type_name} cannot be recorded as CDR: {reason}")]
    Shape {
        /// Type name.
        type_name: &'static str,
        /// Why.
        reason: super::ros2::ShapeError,
    },
    /// A channel's message encoding is neither `cdr` nor `json`.
    #[error("unsupported message encoding {0:?} (rop reads cdr and json)")]
    Encoding(String),
}

/// The message encoding of a recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Encoding {
    /// CDR (ROS 2 messages, `ros2msg` schemas): the sample's bytes behind a 4-byte
    /// encapsulation header; a copy per sample (default).
    #[default]
    Cdr,
    /// JSON with a JSON schema: header, payload fields and the exact bytes in base64
    /// (readable as text, about ten times the CPU and the size).
    Json,
}

impl Encoding {
    /// MCAP channel `message_encoding`.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Self::Cdr => "cdr",
            Self::Json => "json",
        }
    }

    /// MCAP schema encoding.
    pub fn schema_encoding(self) -> &'static str {
        match self {
            Self::Cdr => "ros2msg",
            Self::Json => "jsonschema",
        }
    }

    /// The encoding of an MCAP channel `message_encoding`.
    pub fn from_message_encoding(s: &str) -> Result<Self, CodecError> {
        match s {
            "cdr" => Ok(Self::Cdr),
            "json" => Ok(Self::Json),
            other => Err(CodecError::Encoding(other.to_owned())),
        }
    }
}

/// CDR encapsulation header: XCDR1 (plain CDR), little endian, no options.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Type-erased operations on one message type, chosen by name at run time.
#[derive(Clone, Copy)]
pub struct Codec {
    /// Versioned type name (`rop.ExtMan0.v1`).
    pub type_name: &'static str,
    /// Payload size in bytes.
    pub size: usize,
    payload_json: fn(&[u8], &mut Vec<u8>) -> Result<(), CodecError>,
    schema: fn() -> Value,
    ros2: fn() -> Result<String, super::ros2::ShapeError>,
    check: fn(&[u8]) -> Result<(), msg::Defect>,
}

impl std::fmt::Debug for Codec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Codec")
            .field("type_name", &self.type_name)
            .field("size", &self.size)
            .finish()
    }
}

struct MakeCodec;
impl TypeVisitor for MakeCodec {
    type Out = Codec;
    fn visit<T: Message>(self) -> Codec {
        Codec {
            type_name: T::TYPE_NAME,
            size: std::mem::size_of::<T>(),
            payload_json: payload_json::<T>,
            schema: schema_of::<T>,
            ros2: ros2_of::<T>,
            check: check_of::<T>,
        }
    }
}

fn check_of<T: Message>(raw: &[u8]) -> Result<(), msg::Defect> {
    if raw.len() != std::mem::size_of::<T>() {
        return Err(msg::Defect::new(
            "payload",
            format_args!("{} bytes", raw.len()),
            format_args!("{} has {}", T::TYPE_NAME, std::mem::size_of::<T>()),
        ));
    }
    bytemuck::pod_read_unaligned::<T>(raw).check()
}

impl Codec {
    /// The codec of the type named `name` (full or short name); `None` if rop has no such type.
    pub fn by_name(name: &str) -> Option<Self> {
        if name == Header::TYPE_NAME {
            return None;
        }
        msg::visit_type(name, MakeCodec)
    }

    /// Whether a live process would act on a sample of this type with these payload bytes
    /// ([`Message::check`]; bytes of the wrong size are a defect too).
    pub fn check(&self, raw: &[u8]) -> Result<(), msg::Defect> {
        (self.check)(raw)
    }

    /// The JSON schema (draft 2020-12) of a recorded message of this type.
    pub fn json_schema(&self) -> Value {
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.type_name,
            "type": "object",
            "properties": {
                "header": schema_from_value(&header_value(&Header::default())),
                "payload": (self.schema)(),
                "raw": {"type": "string", "contentEncoding": "base64",
                        "description": "exact payload bytes (little endian, repr(C))"},
            },
            "required": ["header", "payload", "raw"],
        })
    }

    /// The schema name of a recorded message: `rop/msg/<Type>` for CDR (ROS 2 form), the
    /// versioned type name for JSON.
    pub fn schema_name(&self, encoding: Encoding) -> String {
        match encoding {
            Encoding::Cdr => super::ros2::schema_name(self.type_name),
            Encoding::Json => self.type_name.to_owned(),
        }
    }

    /// The schema data of a recorded message: the ROS 2 message definition (CDR), checked
    /// to be the type's bytes, or the JSON schema.
    pub fn schema_data(&self, encoding: Encoding) -> Result<Vec<u8>, CodecError> {
        match encoding {
            Encoding::Cdr => self.ros2msg().map(String::into_bytes),
            Encoding::Json => Ok(serde_json::to_vec(&self.json_schema())?),
        }
    }

    /// The ROS 2 message definition of a recorded CDR message of this type.
    pub fn ros2msg(&self) -> Result<String, CodecError> {
        (self.ros2)().map_err(|reason| CodecError::Shape {
            type_name: self.type_name,
            reason,
        })
    }

    /// Appends the recorded message of one sample in `encoding` to `out`. CDR is only valid
    /// for a type whose [`Self::schema_data`] succeeded (the writer checks this once per
    /// channel).
    pub fn encode_as(
        &self,
        encoding: Encoding,
        header: &Header,
        payload: &[u8],
        out: &mut Vec<u8>,
    ) -> Result<(), CodecError> {
        match encoding {
            Encoding::Json => self.encode(header, payload, out),
            Encoding::Cdr => {
                if payload.len() != self.size {
                    return Err(CodecError::Size {
                        type_name: self.type_name,
                        expected: self.size,
                        found: payload.len(),
                    });
                }
                out.reserve(CDR_LE.len() + 32 + payload.len());
                out.extend_from_slice(&CDR_LE);
                out.extend_from_slice(bytemuck::bytes_of(header));
                out.extend_from_slice(payload);
                Ok(())
            }
        }
    }

    /// Appends the recorded JSON message of one sample to `out`.
    pub fn encode(
        &self,
        header: &Header,
        payload: &[u8],
        out: &mut Vec<u8>,
    ) -> Result<(), CodecError> {
        if payload.len() != self.size {
            return Err(CodecError::Size {
                type_name: self.type_name,
                expected: self.size,
                found: payload.len(),
            });
        }
        // The header by hand: four integers, no allocation (this runs once per sample).
        use std::io::Write as _;
        let _ = write!(
            out,
            "{{\"header\":{{\"seq\":{},\"source\":{},\"tick\":{},\"time_ns\":{}}}",
            header.seq, header.source, header.tick, header.time_ns
        );
        out.extend_from_slice(b",\"payload\":");
        (self.payload_json)(payload, out)?;
        out.extend_from_slice(b",\"raw\":\"");
        // Into the reused buffer, without a String in between.
        let at = out.len();
        out.resize(at + payload.len().div_ceil(3) * 4, 0);
        let n = BASE64
            .encode_slice(payload, &mut out[at..])
            .map_err(|e| CodecError::Malformed(format!("base64: {e}")))?;
        out.truncate(at + n);
        out.extend_from_slice(b"\"}");
        Ok(())
    }

    /// Decodes a recorded message (`message_encoding` of its channel) back to its header
    /// and exact payload bytes.
    pub fn decode(
        &self,
        message_encoding: &str,
        data: &[u8],
    ) -> Result<(Header, Vec<u8>), CodecError> {
        let d = decode_message(message_encoding, data)?;
        if d.1.len() != self.size {
            return Err(CodecError::Size {
                type_name: self.type_name,
                expected: self.size,
                found: d.1.len(),
            });
        }
        Ok(d)
    }

    /// The payload as JSON (for `rop echo` and CSV export).
    pub fn payload_value(&self, payload: &[u8]) -> Result<Value, CodecError> {
        let mut buf = Vec::new();
        (self.payload_json)(payload, &mut buf)?;
        Ok(serde_json::from_slice(&buf)?)
    }
}

/// Header and raw payload bytes of a recorded message, whatever its type, by its channel's
/// `message_encoding` (`cdr` or `json`).
pub fn decode_message(
    message_encoding: &str,
    data: &[u8],
) -> Result<(Header, Vec<u8>), CodecError> {
    match Encoding::from_message_encoding(message_encoding)? {
        Encoding::Json => decode_json(data),
        Encoding::Cdr => decode_cdr(data),
    }
}

/// Header and raw payload bytes of a recorded CDR message.
pub fn decode_cdr(data: &[u8]) -> Result<(Header, Vec<u8>), CodecError> {
    const H: usize = std::mem::size_of::<Header>();
    if data.len() < CDR_LE.len() + H {
        return Err(CodecError::Malformed(format!(
            "CDR message of {} bytes is shorter than its header ({} bytes)",
            data.len(),
            CDR_LE.len() + H
        )));
    }
    if data[..2] != CDR_LE[..2] {
        return Err(CodecError::Malformed(format!(
            "CDR encapsulation {:02x} {:02x} is not plain little-endian CDR (00 01)",
            data[0], data[1]
        )));
    }
    let header: Header = bytemuck::pod_read_unaligned(&data[CDR_LE.len()..CDR_LE.len() + H]);
    Ok((header, data[CDR_LE.len() + H..].to_vec()))
}

/// Header and raw payload bytes of a recorded JSON message, whatever its type.
pub fn decode_json(data: &[u8]) -> Result<(Header, Vec<u8>), CodecError> {
    #[derive(serde::Deserialize)]
    struct Rec<'a> {
        header: Header,
        #[serde(borrow)]
        raw: std::borrow::Cow<'a, str>,
    }
    let r: Rec = serde_json::from_slice(data)?;
    let raw = BASE64
        .decode(r.raw.as_bytes())
        .map_err(|e| CodecError::Malformed(format!("field raw is not base64: {e}")))?;
    Ok((r.header, raw))
}

fn header_value(h: &Header) -> Value {
    json!({"seq": h.seq, "tick": h.tick, "time_ns": h.time_ns, "source": h.source})
}

fn payload_json<T: Message>(payload: &[u8], out: &mut Vec<u8>) -> Result<(), CodecError> {
    let v: T = bytemuck::try_pod_read_unaligned(payload).map_err(|_| CodecError::Size {
        type_name: T::TYPE_NAME,
        expected: std::mem::size_of::<T>(),
        found: payload.len(),
    })?;
    serde_json::to_writer(out, &v)?;
    Ok(())
}

fn ros2_of<T: Message>() -> Result<String, super::ros2::ShapeError> {
    use super::ros2;
    let header = ros2::shape_of(&Header::default())?;
    let zero: T = bytemuck::Zeroable::zeroed();
    let payload = ros2::shape_of(&zero)?;
    let root = ros2::layout(T::TYPE_NAME, std::mem::size_of::<T>(), &header, &payload)?;
    Ok(ros2::definition(T::TYPE_NAME, &root))
}

fn schema_of<T: Message>() -> Value {
    let zero: T = bytemuck::Zeroable::zeroed();
    match serde_json::to_value(zero) {
        Ok(v) => schema_from_value(&v),
        Err(_) => json!({}),
    }
}

/// A JSON schema describing the shape of `v` (as serde writes a `Pod` message).
pub fn schema_from_value(v: &Value) -> Value {
    match v {
        Value::Object(m) => {
            let mut props = Map::new();
            for (k, x) in m {
                props.insert(k.clone(), schema_from_value(x));
            }
            let required: Vec<Value> = m.keys().map(|k| Value::String(k.clone())).collect();
            json!({"type": "object", "properties": props, "required": required})
        }
        Value::Array(a) => {
            let items = a
                .first()
                .map(schema_from_value)
                .unwrap_or_else(|| json!({}));
            json!({"type": "array", "items": items, "minItems": a.len(), "maxItems": a.len()})
        }
        Value::Number(n) if n.is_f64() => json!({"type": ["number", "null"]}),
        Value::Number(_) => json!({"type": "integer"}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Null => json!({"type": ["number", "null"]}),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rop_contracts::msg::ExtMan0;

    #[test]
    fn the_raw_field_is_standard_padded_base64_of_the_exact_bytes() {
        // Every payload length modulo 3 (the padding cases), through encode and decode.
        let c = Codec::by_name("ExtMan0").expect("known");
        let h = Header {
            seq: 3,
            tick: 2,
            time_ns: 1,
            source: 4,
        };
        let v = ExtMan0 {
            time_s: 1.5,
            ..Default::default()
        };
        let payload = bytemuck::bytes_of(&v);
        let mut out = Vec::new();
        c.encode(&h, payload, &mut out).expect("encodes");
        let j: Value = serde_json::from_slice(&out).expect("JSON");
        assert_eq!(
            j["raw"].as_str().expect("raw").len(),
            payload.len().div_ceil(3) * 4
        );
        assert_eq!(decode_json(&out).expect("decodes"), (h, payload.to_vec()));
        for len in 0..7usize {
            let data: Vec<u8> = (0..len).map(|i| (i * 37 + 11) as u8).collect();
            let rec = format!(
                r#"{{"header":{{"seq":1,"source":2,"tick":3,"time_ns":4}},"raw":"{}"}}"#,
                BASE64.encode(&data)
            );
            assert_eq!(decode_json(rec.as_bytes()).expect("decodes").1, data);
        }
        assert_eq!(BASE64.encode(b"foobar"), "Zm9vYmFy");
        let bad = br#"{"header":{"seq":1,"source":2,"tick":3,"time_ns":4},"raw":"Zm9=YmFy"}"#;
        let e = decode_json(bad).expect_err("not base64");
        assert!(e.to_string().contains("field raw is not base64"), "{e}");
    }

    #[test]
    fn a_message_with_nan_round_trips_bit_for_bit() {
        let c = Codec::by_name("ExtMan0").expect("known");
        let v = ExtMan0 {
            agl_m: f64::NAN,
            time_s: 1.5,
            maneuver: 7,
            ..Default::default()
        };
        let h = Header {
            seq: 3,
            tick: 4,
            time_ns: 5,
            source: u64::MAX,
        };
        let mut out = Vec::new();
        c.encode(&h, bytemuck::bytes_of(&v), &mut out)
            .expect("encode");
        let j: Value = serde_json::from_slice(&out).expect("json");
        assert_eq!(j["payload"]["maneuver"], 7);
        assert!(j["payload"]["agl_m"].is_null());
        let (h2, raw) = c.decode("json", &out).expect("decode");
        assert_eq!(h2, h);
        assert_eq!(raw, bytemuck::bytes_of(&v));
    }

    #[test]
    fn schemas_describe_every_type() {
        for (name, _) in rop_contracts::msg::ALL_TYPES {
            if *name == Header::TYPE_NAME {
                continue;
            }
            // Types that msg::visit_type does not dispatch to cannot be recorded; they
            // are listed in the recorder's summary as skipped.
            let Some(c) = Codec::by_name(name) else {
                eprintln!("{name}: not dispatched by msg::visit_type");
                continue;
            };
            let s = c.json_schema();
            assert_eq!(s["title"], *name);
            assert_eq!(s["properties"]["payload"]["type"], "object", "{name}");
        }
        let s = Codec::by_name("ExtMan0").expect("known").json_schema();
        let p = &s["properties"]["payload"]["properties"];
        assert_eq!(p["maneuver"]["type"], "integer");
        assert_eq!(p["pos_ned_m"]["maxItems"], 3);
    }
}
