//! CDR as ROS 2 puts it on the wire: a 4-byte encapsulation header (`00 01 00 00` little
//! endian, `00 00 00 00` big endian), then the body, aligned from the body's first byte.
//! Serde through `re_cdr` (Rerun's CDR codec) does the body.

use crate::error::Ros2Error;
use crate::msg::RosMessage;
use re_cdr::{BigEndian, LittleEndian};
use serde::{Deserialize, Serialize};

/// The header of a little-endian plain-CDR payload, as ROS 2 publishers write it.
pub const CDR_LE_HEADER: [u8; 4] = [0, 1, 0, 0];

/// `msg` as a ROS 2 payload: header, then little-endian CDR.
pub fn encode<M: RosMessage + Serialize>(msg: &M) -> Vec<u8> {
    let mut out = CDR_LE_HEADER.to_vec();
    // Serialising legi's own message structs cannot fail: every field is a CDR shape.
    match re_cdr::to_vec::<M, LittleEndian>(msg) {
        Ok(body) => out.extend_from_slice(&body),
        Err(e) => debug_assert!(false, "{}: {e}", M::TYPE_NAME),
    }
    out
}

/// Whether a payload's body is little endian, from its header.
pub fn little_endian(payload: &[u8]) -> Result<bool, Ros2Error> {
    match payload {
        [_, _, _, _, ..] => match (payload[0], payload[1]) {
            (0, 1) => Ok(true),
            (0, 0) => Ok(false),
            (a, b) => Err(Ros2Error::Encapsulation(a, b)),
        },
        _ => Err(Ros2Error::NoHeader(payload.len())),
    }
}

/// A message from a ROS 2 payload of either byte order; bytes after the message (padding) are
/// ignored. Borrowing messages (a cloud's data) point into `payload`.
pub fn decode<'a, M: RosMessage + Deserialize<'a>>(payload: &'a [u8]) -> Result<M, Ros2Error> {
    let le = little_endian(payload)?;
    let body = &payload[4..];
    let r = if le { re_cdr::from_bytes::<M, LittleEndian>(body) } else { re_cdr::from_bytes::<M, BigEndian>(body) };
    r.map(|(m, _)| m).map_err(|e| Ros2Error::Cdr { type_name: M::TYPE_NAME, detail: e.to_string() })
}
