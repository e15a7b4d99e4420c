//! The typed frame: a message's bytes with its type name, size and header in one datagram,
//! the UDP baseline of `rop bench bus` (the bridge's datalink form, which fragments and
//! carries any rop type by name, is `rop-bridge`'s).
//!
//! Layout (little-endian): magic `b"ROPW"`, frame version `u16`, type-name length `u16`,
//! payload length `u32`, the type name (UTF-8), the [`Header`] (32 bytes), the payload bytes.
//! Decoding checks every one of them against the expected type, so a frame of another type
//! or size is refused with an error saying what it was, never misread. rop targets
//! little-endian machines only; the payload is the message's native `Pod` bytes.

use rop_contracts::msg::{Header, Message};

/// First bytes of every frame.
pub const MAGIC: &[u8; 4] = b"ROPW";
/// Frame format version.
pub const VERSION: u16 = 1;
const FIXED: usize = 4 + 2 + 2 + 4;

/// Why a frame was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum WireError {
    /// Shorter than its own lengths say.
    #[error("frame truncated: {len} bytes, needs {needed}")]
    Truncated {
        /// Bytes present.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
    /// Not a rop frame.
    #[error("not a rop frame (bad magic {found:02x?})")]
    BadMagic {
        /// The first bytes.
        found: [u8; 4],
    },
    /// A frame format this build does not read.
    #[error("frame version {found}, this build reads version {VERSION}")]
    BadVersion {
        /// Version found.
        found: u16,
    },
    /// Another message type.
    #[error("frame carries {found:?}, expected {expected:?}")]
    WrongType {
        /// Expected type name.
        expected: &'static str,
        /// Type name found.
        found: String,
    },
    /// Right name, wrong size: a build with another layout.
    #[error("frame of {type_name:?} has {found} payload bytes, expected {expected}")]
    WrongSize {
        /// Type name.
        type_name: &'static str,
        /// Expected size.
        expected: usize,
        /// Size found.
        found: usize,
    },
}

/// Appends the frame of `value` to `out`.
pub fn encode<T: Message>(header: &Header, value: &T, out: &mut Vec<u8>) {
    let name = T::TYPE_NAME.as_bytes();
    let payload = bytemuck::bytes_of(value);
    out.reserve(FIXED + name.len() + 32 + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(name.len() as u16).to_le_bytes());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(name);
    out.extend_from_slice(bytemuck::bytes_of(header));
    out.extend_from_slice(payload);
}

/// The type name of a frame, without decoding it.
pub fn peek_type(frame: &[u8]) -> Result<String, WireError> {
    let (name, _, _) = split(frame)?;
    Ok(String::from_utf8_lossy(name).into_owned())
}

/// Name, header and payload bytes of a frame.
type Parts<'a> = (&'a [u8], &'a [u8], &'a [u8]);

fn split(frame: &[u8]) -> Result<Parts<'_>, WireError> {
    if frame.len() < FIXED {
        return Err(WireError::Truncated {
            len: frame.len(),
            needed: FIXED,
        });
    }
    let mut magic = [0u8; 4];
    magic.copy_from_slice(&frame[0..4]);
    if &magic != MAGIC {
        return Err(WireError::BadMagic { found: magic });
    }
    let version = u16::from_le_bytes([frame[4], frame[5]]);
    if version != VERSION {
        return Err(WireError::BadVersion { found: version });
    }
    let name_len = usize::from(u16::from_le_bytes([frame[6], frame[7]]));
    let payload_len = u32::from_le_bytes([frame[8], frame[9], frame[10], frame[11]]) as usize;
    let needed = FIXED + name_len + 32 + payload_len;
    if frame.len() < needed {
        return Err(WireError::Truncated {
            len: frame.len(),
            needed,
        });
    }
    let name = &frame[FIXED..FIXED + name_len];
    let header = &frame[FIXED + name_len..FIXED + name_len + 32];
    let payload = &frame[FIXED + name_len + 32..needed];
    Ok((name, header, payload))
}

/// Decodes a frame of type `T`, checking name and size. Returns header, value and the
/// number of bytes consumed.
pub fn decode<T: Message>(frame: &[u8]) -> Result<(Header, T, usize), WireError> {
    let (name, header, payload) = split(frame)?;
    if name != T::TYPE_NAME.as_bytes() {
        return Err(WireError::WrongType {
            expected: T::TYPE_NAME,
            found: String::from_utf8_lossy(name).into_owned(),
        });
    }
    if payload.len() != std::mem::size_of::<T>() {
        return Err(WireError::WrongSize {
            type_name: T::TYPE_NAME,
            expected: std::mem::size_of::<T>(),
            found: payload.len(),
        });
    }
    let header: Header = bytemuck::pod_read_unaligned(header);
    let value: T = bytemuck::pod_read_unaligned(payload);
    Ok((header, value, FIXED + name.len() + 32 + payload.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rop_contracts::msg::{ExtMan0, ExtMan1, PlannedSegment};

    fn frame_of<T: Message>(v: &T) -> Vec<u8> {
        let h = Header {
            seq: 7,
            tick: 3,
            time_ns: 30,
            source: 9,
        };
        let mut out = Vec::new();
        encode(&h, v, &mut out);
        out
    }

    #[test]
    fn round_trips_every_field() {
        let mut m = ExtMan1 {
            time_s: 1.5,
            heading_rad: 0.25,
            maneuver: 3,
            valid: 1,
            ..Default::default()
        };
        m.pos_ned_m = [1.0, -2.0, -150.0];
        let f = frame_of(&m);
        let (h, back, used) = decode::<ExtMan1>(&f).unwrap();
        assert_eq!(back, m);
        assert_eq!(h.seq, 7);
        assert_eq!(used, f.len());
        let mut seg = PlannedSegment {
            n_points: 2,
            valid: 1,
            ..Default::default()
        };
        seg.points[1].north_m = 42.0;
        let (_, back, _) = decode::<PlannedSegment>(&frame_of(&seg)).unwrap();
        assert_eq!(back.points[1].north_m, 42.0);
    }

    #[test]
    fn refuses_another_type() {
        let f = frame_of(&ExtMan0::default());
        let e = decode::<ExtMan1>(&f).unwrap_err();
        assert_eq!(
            e,
            WireError::WrongType {
                expected: "rop.ExtMan1.v1",
                found: "rop.ExtMan0.v1".into()
            }
        );
        assert!(e.to_string().contains("rop.ExtMan0.v1"));
    }

    #[test]
    fn refuses_a_wrong_size_under_the_right_name() {
        let mut f = frame_of(&ExtMan1::default());
        // Claim 8 bytes less payload and drop them: same name, other layout.
        let len = u32::from_le_bytes([f[8], f[9], f[10], f[11]]) - 8;
        f[8..12].copy_from_slice(&len.to_le_bytes());
        f.truncate(f.len() - 8);
        let e = decode::<ExtMan1>(&f).unwrap_err();
        assert!(matches!(e, WireError::WrongSize { found, expected, .. } if found + 8 == expected));
    }

    #[test]
    fn refuses_truncation_and_garbage() {
        let f = frame_of(&ExtMan1::default());
        assert!(matches!(
            decode::<ExtMan1>(&f[..f.len() - 1]),
            Err(WireError::Truncated { .. })
        ));
        assert!(matches!(
            decode::<ExtMan1>(b"XXXXYYYYZZZZ"),
            Err(WireError::BadMagic { .. })
        ));
        let mut v = f.clone();
        v[4] = 9;
        assert!(matches!(
            decode::<ExtMan1>(&v),
            Err(WireError::BadVersion { found: 9 })
        ));
    }
}
