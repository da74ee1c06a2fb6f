//! Point-cloud file readers. Parsers are pure functions over bytes; [`read_path`] is the one
//! convenience that touches the file system.

pub mod lzf;
pub mod pcd;
pub mod ply;

use crate::config::PerceptionConfig;
use legi_core::{PointCloud, Pose};
use thiserror::Error;

/// A cloud read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudFile {
    /// The points, organised when the file says so (PCD `HEIGHT > 1`), in the file's frame, m.
    pub cloud: PointCloud,
    /// Per point colour, when the file has one (PCD rgb/rgba, PLY red/green/blue).
    pub colours: Option<Vec<[u8; 3]>>,
    /// The PCD `VIEWPOINT`, unless absent or the identity PCD writes by default.
    pub viewpoint: Option<Pose>,
}

/// A cloud that cannot be placed in the robot frame.
#[derive(Debug, Clone, Copy, Error, PartialEq, Eq)]
#[error("no camera pose: the file has no VIEWPOINT and the config no camera_pose")]
pub struct NoCameraPose;

impl CloudFile {
    /// Where the camera was in the robot frame: the config's `camera_pose` when it has one (a
    /// fixed mount), else the file's VIEWPOINT (the synthetic frames record it there).
    pub fn camera_pose(&self, config: &PerceptionConfig) -> Result<Pose, NoCameraPose> {
        config.camera_pose.or(self.viewpoint).ok_or(NoCameraPose)
    }
}

/// Why a point-cloud file cannot be read.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum FormatError {
    /// Neither a PLY magic line nor a PCD header.
    #[error("not a PCD or PLY file")]
    UnknownFormat,
    /// A header line that cannot be read.
    #[error("bad header line {line}: {why}")]
    BadHeader {
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        why: String,
    },
    /// A header entry the format requires is absent (e.g. `WIDTH`, `DATA`, `end_header`).
    #[error("header field {0} is missing")]
    MissingHeader(&'static str),
    /// The points lack a field the reader needs (`x`, `y`, `z`, or PLY's `vertex` element).
    #[error("the file has no {0} field")]
    MissingField(&'static str),
    /// A valid file in a variant this reader does not handle (data encoding, field type, PLY
    /// format); the text says which.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// Header entries contradict each other (e.g. `POINTS` is not `WIDTH x HEIGHT`).
    #[error("inconsistent header: {0}")]
    Inconsistent(String),
    /// The data ends before the header's points do: `needed` and `have` count bytes of binary
    /// data, points of ASCII data.
    #[error("truncated data: need {needed} bytes, have {have}")]
    Truncated {
        /// What the header asks for.
        needed: u64,
        /// What the file holds.
        have: u64,
    },
    /// A value of a point cannot be read.
    #[error("bad data at point {point}: {why}")]
    BadData {
        /// 0-based index of the point (PLY: of the element) being read.
        point: usize,
        /// What is wrong with it.
        why: String,
    },
    /// PCD `binary_compressed` data that does not decompress (LZF) to the size the header says.
    #[error("compressed data is corrupt: {0}")]
    Compression(String),
    /// [`read_path`] could not read the file.
    #[error("cannot read {path}: {why}")]
    Io {
        /// The path asked for.
        path: String,
        /// The operating system's error.
        why: String,
    },
}

/// Parses PCD or PLY, chosen by the content.
pub fn parse_cloud(bytes: &[u8]) -> Result<CloudFile, FormatError> {
    if bytes.starts_with(b"ply") {
        ply::parse(bytes)
    } else if looks_like_pcd(bytes) {
        pcd::parse(bytes)
    } else {
        Err(FormatError::UnknownFormat)
    }
}

fn looks_like_pcd(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(4096)];
    let text = String::from_utf8_lossy(head);
    text.lines().any(|l| {
        let l = l.trim_start();
        l.starts_with("FIELDS") || l.starts_with("VERSION") || l.starts_with("# .PCD")
    })
}

/// Reads and parses a file.
pub fn read_path(path: &std::path::Path) -> Result<CloudFile, FormatError> {
    let bytes =
        std::fs::read(path).map_err(|e| FormatError::Io { path: path.display().to_string(), why: e.to_string() })?;
    parse_cloud(&bytes)
}

/// Splits off the text header: returns the header lines (with 1-based numbers) up to and
/// including the line starting with `last_key`, and the byte offset of the data after it.
/// Numbered header lines and the offset where the data starts.
pub(crate) type Header<'a> = (Vec<(usize, &'a str)>, usize);

pub(crate) fn split_header<'a>(bytes: &'a [u8], last_key: &str, max_lines: usize) -> Result<Header<'a>, FormatError> {
    let mut lines = Vec::new();
    let mut pos = 0usize;
    let mut number = 0usize;
    while pos < bytes.len() {
        number += 1;
        if number > max_lines {
            return Err(FormatError::BadHeader {
                line: number,
                why: format!("no {last_key} line in the first {max_lines} lines"),
            });
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map(|i| pos + i);
        let (line_end, next) = match end {
            Some(e) => (e, e + 1),
            None => (bytes.len(), bytes.len()),
        };
        let raw = &bytes[pos..line_end];
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let line =
            std::str::from_utf8(raw).map_err(|_| FormatError::BadHeader { line: number, why: "not text".into() })?;
        pos = next;
        let is_last = line.split_whitespace().next() == Some(last_key);
        lines.push((number, line));
        if is_last {
            return Ok((lines, pos));
        }
    }
    Err(FormatError::MissingHeader(if last_key == "DATA" { "DATA" } else { "end_header" }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_configs_camera_pose_wins_over_the_files_viewpoint() {
        let viewpoint = Pose::camera_pitched_down([0.15, 0.0, 0.25], 0.7);
        let file = CloudFile { cloud: PointCloud::unorganised(Vec::new()), colours: None, viewpoint: Some(viewpoint) };
        assert_eq!(file.camera_pose(&PerceptionConfig::default()), Ok(viewpoint));
        let sensor = PerceptionConfig::sensor_frame();
        assert_eq!(file.camera_pose(&sensor).ok(), sensor.camera_pose);
        let bare = CloudFile { viewpoint: None, ..file };
        assert_eq!(bare.camera_pose(&PerceptionConfig::default()), Err(NoCameraPose));
    }
}
