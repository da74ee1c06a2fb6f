//! The attachment rmw_zenoh puts on every sample and without which its subscribers drop the
//! sample: the sequence number (i64), the source timestamp (i64 ns), then the publisher's GID
//! as a sequence: its length as one LEB128 byte (16) and 16 bytes (`attachment_helpers.cpp`,
//! written with zenoh-ext's serializer: integers little endian). 33 bytes.

use crate::error::Ros2Error;

/// Bytes of a GID.
pub const GID_LEN: usize = 16;
/// Bytes of an attachment.
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;

/// One sample's attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// The publisher's count of samples, from 1.
    pub sequence_number: i64,
    /// When the publisher sent it, ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's global id.
    pub gid: [u8; GID_LEN],
}

impl Attachment {
    /// The 33 bytes on the wire.
    pub fn to_bytes(&self) -> [u8; ATTACHMENT_LEN] {
        let mut out = [0u8; ATTACHMENT_LEN];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = GID_LEN as u8;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    /// An attachment from the wire; anything but 33 bytes with a GID of 16 is an error.
    pub fn from_bytes(b: &[u8]) -> Result<Attachment, Ros2Error> {
        if b.len() != ATTACHMENT_LEN || b[16] as usize != GID_LEN {
            return Err(Ros2Error::Attachment(format!(
                "expected {ATTACHMENT_LEN} bytes (i64, i64, GID length 16, GID), got {} bytes{}",
                b.len(),
                b.get(16).map(|l| format!(", GID length {l}")).unwrap_or_default()
            )));
        }
        let i64_at = |o: usize| {
            let mut x = [0u8; 8];
            x.copy_from_slice(&b[o..o + 8]);
            i64::from_le_bytes(x)
        };
        let mut gid = [0u8; GID_LEN];
        gid.copy_from_slice(&b[17..]);
        Ok(Attachment { sequence_number: i64_at(0), source_timestamp_ns: i64_at(8), gid })
    }
}

/// A publisher's GID as rmw_zenoh makes it: the XXH3-128 hash of its liveliness token,
/// low 64 bits first, each little endian.
pub fn gid_of_token(token: &str) -> [u8; GID_LEN] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut gid = [0u8; GID_LEN];
    gid[..8].copy_from_slice(&(h as u64).to_le_bytes());
    gid[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    gid
}
