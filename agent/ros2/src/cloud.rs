//! Clouds from the D435's ROS 2 topics: a `PointCloud2` of any field layout (ordered or not,
//! either byte order, float32 or float64 coordinates), or a depth image (`16UC1` mm or `32FC1`
//! m) with its `CameraInfo`. Points stay in the camera's optical frame (x right, y down, z
//! forward). An ordered cloud keeps its layout with invalid returns in place (NaN, or (0,0,0)
//! as librealsense writes for no depth), as legi's `PointCloud` holds them and perception drops
//! them; an unordered cloud drops them here. A received cloud whose x, y, z are little-endian
//! float32 with its rows back to back (realsense2_camera's) is not decoded at all: it stays in
//! its payload and perception reads it there ([`frame_cloud`]), invalid returns in place.

use crate::cdr::decode;
use crate::error::Ros2Error;
use crate::msg::{CameraInfo, Image, PointCloud2, PointField};
use legi_core::{FrameCloud, PointCloud, PointLayout, RawCloud, SharedBytes};
use std::ops::Range;

fn bad(detail: String) -> Ros2Error {
    Ros2Error::Cloud(detail)
}

/// Where a coordinate sits in a point and how it is stored.
#[derive(Debug, Clone, Copy)]
struct Coord {
    offset: usize,
    float64: bool,
}

fn coord(msg: &PointCloud2<'_>, name: &str) -> Result<Coord, Ros2Error> {
    let f = msg.fields.iter().find(|f| f.name == name).ok_or_else(|| {
        let names: Vec<&str> = msg.fields.iter().map(|f| f.name.as_str()).collect();
        bad(format!("PointCloud2 has no '{name}' field (fields: {names:?})"))
    })?;
    let float64 = match f.datatype {
        PointField::FLOAT32 => false,
        PointField::FLOAT64 => true,
        t => {
            return Err(bad(format!(
                "PointCloud2 field '{name}' has datatype {t}; x, y, z must be FLOAT32 (7) or FLOAT64 (8)"
            )))
        }
    };
    if f.count == 0 {
        return Err(bad(format!("PointCloud2 field '{name}' has count 0")));
    }
    let size = if float64 { 8 } else { 4 };
    if f.offset as u64 + size > msg.point_step as u64 {
        return Err(bad(format!(
            "PointCloud2 field '{name}' at offset {} ({size} bytes) runs past point_step {}",
            f.offset, msg.point_step
        )));
    }
    Ok(Coord { offset: f.offset as usize, float64 })
}

/// The cloud a `PointCloud2` holds.
pub fn from_point_cloud2(msg: &PointCloud2<'_>) -> Result<PointCloud, Ros2Error> {
    let mut out = PointCloud::default();
    read_point_cloud2(msg, &mut out)?;
    Ok(out)
}

/// The cloud a received `PointCloud2` payload holds, kept in the payload and read there when
/// its points allow (little-endian float32 x, y, z and rows back to back, as realsense2_camera
/// publishes them), else decoded into legi's points ([`from_point_cloud2`]'s rules). Either way
/// the message is checked whole: a bad layout or short data is an error, not a short cloud.
pub fn frame_cloud(payload: SharedBytes) -> Result<FrameCloud, Ros2Error> {
    let bytes: &[u8] = (*payload).as_ref();
    let msg = decode::<PointCloud2>(bytes)?;
    match in_place(&msg, bytes)? {
        Some((range, layout)) => RawCloud::new(payload.clone(), range, msg.width, msg.height, layout)
            .map(FrameCloud::Raw)
            .map_err(|e| bad(e.to_string())),
        None => from_point_cloud2(&msg).map(FrameCloud::Points),
    }
}

/// Where `msg`'s points lie in `payload` and their layout, when they can be read there.
fn in_place(msg: &PointCloud2<'_>, payload: &[u8]) -> Result<Option<(Range<usize>, PointLayout)>, Ros2Error> {
    let [x, y, z] = [coord(msg, "x")?, coord(msg, "y")?, coord(msg, "z")?];
    let (w, h, step) = (msg.width as usize, msg.height as usize, msg.point_step as usize);
    let packed_rows = h <= 1 || msg.row_step as usize == w * step;
    if msg.is_bigendian || x.float64 || y.float64 || z.float64 || !packed_rows || w == 0 || h == 0 {
        return Ok(None);
    }
    // The data borrowed from the payload (the decoder does not copy a uint8[]): its offset.
    // (Data before the payload wraps to an offset past its end.) Its size against the points
    // is RawCloud::new's check.
    let data: &[u8] = &msg.data.0;
    let start = (data.as_ptr() as usize).wrapping_sub(payload.as_ptr() as usize);
    if start.checked_add(data.len()).is_none_or(|end| end > payload.len()) {
        return Ok(None);
    }
    let layout = PointLayout { stride: step, offsets: [x.offset, y.offset, z.offset] };
    Ok(Some((start..start + data.len(), layout)))
}

/// As [`from_point_cloud2`], into `out` (its buffer reused: a stream of frames allocates, and
/// faults in, no new 3.7 MB each). On an error `out` is left empty.
pub fn read_point_cloud2(msg: &PointCloud2<'_>, out: &mut PointCloud) -> Result<(), Ros2Error> {
    out.points.clear();
    out.width = 0;
    out.height = 1;
    let [x, y, z] = [coord(msg, "x")?, coord(msg, "y")?, coord(msg, "z")?];
    // u128: the header's u32 products and their sum cannot overflow.
    let (w, h) = (u128::from(msg.width), u128::from(msg.height));
    let (step, row) = (u128::from(msg.point_step), u128::from(msg.row_step));
    if w == 0 || h == 0 {
        // No points, whatever the rows say (found by the fuzzer: rows past the data).
        return Ok(());
    }
    if w * step > row {
        return Err(bad(format!("PointCloud2 row_step {row} is less than width {w} x point_step {step}")));
    }
    let needed = (h - 1) * row + w * step;
    let data: &[u8] = &msg.data.0;
    if (data.len() as u128) < needed {
        return Err(bad(format!(
            "PointCloud2 of {w}x{h} points ({step} bytes each, rows of {row}) needs {needed} bytes of data, has {}",
            data.len()
        )));
    }
    let be = msg.is_bigendian;
    let read = |p: &[u8], c: Coord| -> f32 {
        let o = c.offset;
        match (c.float64, be) {
            (false, false) => f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]),
            (false, true) => f32::from_be_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]),
            (true, _) => {
                let mut b = [0u8; 8];
                b.copy_from_slice(&p[o..o + 8]);
                (if be { f64::from_be_bytes(b) } else { f64::from_le_bytes(b) }) as f32
            }
        }
    };
    let (w, h, step, row) = (w as usize, h as usize, step as usize, row as usize);
    let points = &mut out.points;
    points.reserve(w * h);
    let f32_le = !be && !x.float64 && !y.float64 && !z.float64;
    let realsense = f32_le && step == 16 && (x.offset, y.offset, z.offset) == (0, 4, 8);
    let f = |p: &[u8], o: usize| f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]);
    for r in 0..h {
        let line = &data[r * row..r * row + w * step];
        if realsense {
            // realsense2_camera's layout: fixed offsets the compiler can see.
            points.extend(line.chunks_exact(16).map(|p| [f(p, 0), f(p, 4), f(p, 8)]));
        } else if f32_le {
            let (ox, oy, oz) = (x.offset, y.offset, z.offset);
            points.extend(line.chunks_exact(step.max(1)).take(w).map(|p| [f(p, ox), f(p, oy), f(p, oz)]));
        } else {
            points.extend(line.chunks_exact(step.max(1)).take(w).map(|p| [read(p, x), read(p, y), read(p, z)]));
        }
    }
    if h > 1 {
        out.width = msg.width;
        out.height = msg.height;
    } else {
        points.retain(PointCloud::is_valid_point);
        out.width = points.len() as u32;
    }
    Ok(())
}

/// The ordered cloud a depth image makes through its camera's intrinsics (`K`: the image is
/// rectified, as `depth/image_rect_raw` is). Pixels with no depth (0, NaN) stay in place as NaN.
pub fn from_depth_image(image: &Image<'_>, info: &CameraInfo) -> Result<PointCloud, Ros2Error> {
    if (image.width, image.height) != (info.width, info.height) {
        return Err(bad(format!(
            "depth image is {}x{} but its camera_info is for {}x{}",
            image.width, image.height, info.width, info.height
        )));
    }
    let (fx, fy, cx, cy) = (info.k[0], info.k[4], info.k[2], info.k[5]);
    if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0 && cx.is_finite() && cy.is_finite()) {
        return Err(bad(format!("camera_info K has no usable focal lengths (fx {fx}, fy {fy}, cx {cx}, cy {cy})")));
    }
    let (bytes, metres_per_unit): (usize, f64) = match image.encoding.as_str() {
        "16UC1" | "mono16" => (2, 1e-3),
        "32FC1" => (4, 1.0),
        e => return Err(bad(format!("depth image encoding '{e}' is neither 16UC1 (mm) nor 32FC1 (m)"))),
    };
    let (w, h, step) = (image.width as usize, image.height as usize, image.step as usize);
    if step < w * bytes || image.data.0.len() < step * h {
        return Err(bad(format!(
            "depth image {w}x{h} ({bytes} bytes a pixel) has step {step} and {} bytes of data",
            image.data.0.len()
        )));
    }
    let be = image.is_bigendian != 0;
    let mut points = Vec::with_capacity(w * h);
    for v in 0..h {
        let line = &image.data.0[v * step..v * step + w * bytes];
        for (u, px) in line.chunks_exact(bytes).enumerate() {
            let raw = match (bytes, be) {
                (2, false) => u16::from_le_bytes([px[0], px[1]]) as f64,
                (2, true) => u16::from_be_bytes([px[0], px[1]]) as f64,
                (_, false) => f32::from_le_bytes([px[0], px[1], px[2], px[3]]) as f64,
                (_, true) => f32::from_be_bytes([px[0], px[1], px[2], px[3]]) as f64,
            };
            let z = raw * metres_per_unit;
            points.push(if z.is_finite() && z > 0.0 {
                [((u as f64 - cx) * z / fx) as f32, ((v as f64 - cy) * z / fy) as f32, z as f32]
            } else {
                [f32::NAN; 3]
            });
        }
    }
    PointCloud::organised(image.width, image.height, points).map_err(|e| bad(e.to_string()))
}

/// `cloud` as realsense2_camera publishes one: x y z rgb float32 (16 bytes a point, a grey
/// texture), little endian, its layout kept. For drivers, recorders and benchmarks.
pub fn to_point_cloud2(cloud: &PointCloud, header: crate::msg::Header) -> PointCloud2<'static> {
    let mut data = Vec::with_capacity(cloud.points.len() * 16);
    for p in &cloud.points {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
        data.extend_from_slice(&0x0080_8080u32.to_le_bytes());
    }
    let fields = ["x", "y", "z", "rgb"]
        .iter()
        .zip(0u32..)
        .map(|(n, i)| PointField { name: (*n).into(), offset: 4 * i, datatype: PointField::FLOAT32, count: 1 })
        .collect();
    PointCloud2 {
        header,
        height: cloud.height,
        width: cloud.width,
        fields,
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * cloud.width,
        data: crate::msg::Bytes(std::borrow::Cow::Owned(data)),
        is_dense: false,
    }
}
