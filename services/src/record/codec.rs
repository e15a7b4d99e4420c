//! Per-type encoding of recorded samples: JSON messages, JSON schemas, and the exact bytes.
//!
//! A recorded message is one JSON object per sample:
//! `{"header":{"seq":..,"tick":..,"time_ns":..,"source":..},"payload":{..},"raw":"<base64>"}`.
//! `payload` is the message as serde writes it (so Foxglove can plot every field); `raw` is
//! the payload's exact bytes in base64, because JSON cannot carry NaN or infinity (serde_json
//! writes them as `null`) and replay must be bit for bit. The JSON schema of each type is
//! derived from the serde form of its all-zero value: objects, fixed-length arrays, integers
//! and numbers, which is all a `Pod` message can hold.

use serde_json::{Map, Value, json};

use crate::msg::{self, Header, Message, TypeVisitor};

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
}

/// Type-erased operations on one message type, chosen by name at run time.
#[derive(Clone, Copy)]
pub struct Codec {
    /// Versioned type name (`rop.ExtMan0.v1`).
    pub type_name: &'static str,
    /// Payload size in bytes.
    pub size: usize,
    payload_json: fn(&[u8], &mut Vec<u8>) -> Result<(), CodecError>,
    schema: fn() -> Value,
    pub(crate) live: crate::record::live::LiveOps,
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
            live: crate::record::live::LiveOps::of::<T>(),
        }
    }
}

impl Codec {
    /// The codec of the type named `name` (full or short name); `None` if rop has no such type.
    pub fn by_name(name: &str) -> Option<Self> {
        if name == Header::TYPE_NAME {
            return None;
        }
        msg::visit_type(name, MakeCodec)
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
        base64_encode(payload, out);
        out.extend_from_slice(b"\"}");
        Ok(())
    }

    /// Decodes a recorded JSON message back to its header and exact payload bytes.
    pub fn decode(&self, data: &[u8]) -> Result<(Header, Vec<u8>), CodecError> {
        let d = decode_message(data)?;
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

/// Header and raw payload bytes of a recorded JSON message, whatever its type.
pub fn decode_message(data: &[u8]) -> Result<(Header, Vec<u8>), CodecError> {
    #[derive(serde::Deserialize)]
    struct Rec<'a> {
        header: Header,
        #[serde(borrow)]
        raw: std::borrow::Cow<'a, str>,
    }
    let r: Rec = serde_json::from_slice(data)?;
    let raw = base64_decode(r.raw.as_bytes())
        .ok_or_else(|| CodecError::Malformed("field raw is not base64".into()))?;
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

const B64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 with padding.
pub fn base64_encode(data: &[u8], out: &mut Vec<u8>) {
    out.reserve(data.len().div_ceil(3) * 4);
    let mut chunks = data.chunks_exact(3);
    for c in &mut chunks {
        let n = (u32::from(c[0]) << 16) | (u32::from(c[1]) << 8) | u32::from(c[2]);
        out.extend_from_slice(&[
            B64[(n >> 18) as usize & 63],
            B64[(n >> 12) as usize & 63],
            B64[(n >> 6) as usize & 63],
            B64[n as usize & 63],
        ]);
    }
    let rest = chunks.remainder();
    if !rest.is_empty() {
        let b1 = rest.get(1).copied().unwrap_or(0);
        let n = (u32::from(rest[0]) << 16) | (u32::from(b1) << 8);
        out.extend_from_slice(&[
            B64[(n >> 18) as usize & 63],
            B64[(n >> 12) as usize & 63],
            if rest.len() > 1 {
                B64[(n >> 6) as usize & 63]
            } else {
                b'='
            },
            b'=',
        ]);
    }
}

/// Decodes standard base64 with padding; `None` if it is not.
pub fn base64_decode(s: &[u8]) -> Option<Vec<u8>> {
    fn val(c: u8) -> Option<u32> {
        Some(u32::from(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        }))
    }
    if !s.len().is_multiple_of(4) {
        return None;
    }
    let mut out = Vec::with_capacity(s.len() / 4 * 3);
    for (i, q) in s.chunks(4).enumerate() {
        let last = i + 1 == s.len() / 4;
        let pad = q.iter().rev().take_while(|&&c| c == b'=').count();
        if pad > 2 || (pad > 0 && !last) {
            return None;
        }
        let mut n = 0u32;
        for &c in &q[..4 - pad] {
            n = (n << 6) | val(c)?;
        }
        n <<= 6 * pad as u32;
        out.push((n >> 16) as u8);
        if pad < 2 {
            out.push((n >> 8) as u8);
        }
        if pad < 1 {
            out.push(n as u8);
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::ExtMan0;

    #[test]
    fn base64_round_trips_every_length() {
        for len in 0..40usize {
            let data: Vec<u8> = (0..len).map(|i| (i * 37 + 11) as u8).collect();
            let mut enc = Vec::new();
            base64_encode(&data, &mut enc);
            assert_eq!(base64_decode(&enc).as_deref(), Some(&data[..]));
        }
        let mut enc = Vec::new();
        base64_encode(b"foobar", &mut enc);
        assert_eq!(enc, b"Zm9vYmFy");
        assert!(base64_decode(b"Zm9=YmFy").is_none());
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
        let (h2, raw) = c.decode(&out).expect("decode");
        assert_eq!(h2, h);
        assert_eq!(raw, bytemuck::bytes_of(&v));
    }

    #[test]
    fn schemas_describe_every_type() {
        for (name, _) in crate::msg::ALL_TYPES {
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
