//! The cloud a depth frame carries: legi's own points (the simulator, files, bags decoded), or
//! the bytes a driver's message came in, kept as they arrived and read in place (a 640x480
//! `PointCloud2` of x y z rgb is 4.9 MB: copying it into triples costs as much as reading it).

use crate::cloud::{CloudError, PointCloud};
use crate::cloud_view::{CloudView, PointLayout, StridedPoints};
use std::borrow::Cow;
use std::fmt;
use std::ops::Range;
use std::sync::Arc;

/// Bytes shared with whoever received them (a message payload), read-only.
pub type SharedBytes = Arc<dyn AsRef<[u8]> + Send + Sync>;

/// Points in a driver's records inside a received message: row-major, invalid returns in place,
/// layout and size checked when made.
#[derive(Clone)]
pub struct RawCloud {
    bytes: SharedBytes,
    range: Range<usize>,
    width: u32,
    height: u32,
    layout: PointLayout,
}

impl RawCloud {
    /// `width x height` records of `layout` (rows back to back) at `range` of `bytes`.
    pub fn new(
        bytes: SharedBytes,
        range: Range<usize>,
        width: u32,
        height: u32,
        layout: PointLayout,
    ) -> Result<RawCloud, CloudError> {
        let count = usize::try_from(u64::from(width) * u64::from(height)).unwrap_or(usize::MAX);
        let all: &[u8] = (*bytes).as_ref();
        let data = all.get(range.clone()).unwrap_or(&[]);
        StridedPoints::new(data, layout, count)?;
        let range = range.start..range.start + count * layout.stride;
        Ok(RawCloud { bytes, range, width, height: height.max(1), layout })
    }

    /// The points, read in place.
    pub fn view(&self) -> CloudView<'_> {
        let all: &[u8] = (*self.bytes).as_ref();
        let data = all.get(self.range.clone()).unwrap_or(&[]);
        // Checked in `new` (the bytes are shared read-only, so they are still what was checked).
        StridedPoints::new(data, self.layout, self.len()).map_or(CloudView::Packed(&[]), CloudView::Strided)
    }

    /// Number of points, invalid returns included.
    pub fn len(&self) -> usize {
        self.range.len() / self.layout.stride
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.range.is_empty()
    }

    /// Where x, y and z sit in a record.
    pub fn layout(&self) -> PointLayout {
        self.layout
    }
}

impl fmt::Debug for RawCloud {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RawCloud")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("layout", &self.layout)
            .field("bytes", &self.range.len())
            .finish()
    }
}

impl PartialEq for RawCloud {
    fn eq(&self, other: &Self) -> bool {
        let bits = |c: &RawCloud| c.view().iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
        (self.width, self.height) == (other.width, other.height) && bits(self) == bits(other)
    }
}

/// The cloud of one depth frame, in the camera's optical frame.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameCloud {
    /// legi's own points.
    Points(PointCloud),
    /// A driver's message, read in place.
    Raw(RawCloud),
}

impl FrameCloud {
    /// The points, borrowed.
    pub fn view(&self) -> CloudView<'_> {
        match self {
            FrameCloud::Points(c) => CloudView::Packed(&c.points),
            FrameCloud::Raw(r) => r.view(),
        }
    }

    /// Columns of an organised cloud; the number of points when unorganised.
    pub fn width(&self) -> u32 {
        match self {
            FrameCloud::Points(c) => c.width,
            FrameCloud::Raw(r) => r.width,
        }
    }

    /// Rows of an organised cloud; 1 when unorganised.
    pub fn height(&self) -> u32 {
        match self {
            FrameCloud::Points(c) => c.height,
            FrameCloud::Raw(r) => r.height,
        }
    }

    /// Number of points, invalid returns included.
    pub fn len(&self) -> usize {
        self.view().len()
    }

    /// True when the frame holds no points at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The cloud as legi's own points (copied from a driver's records).
    pub fn to_points(&self) -> Cow<'_, PointCloud> {
        match self {
            FrameCloud::Points(c) => Cow::Borrowed(c),
            FrameCloud::Raw(r) => {
                Cow::Owned(PointCloud { width: r.width, height: r.height, points: r.view().to_vec() })
            }
        }
    }
}

impl From<PointCloud> for FrameCloud {
    fn from(cloud: PointCloud) -> Self {
        FrameCloud::Points(cloud)
    }
}

impl<'a> From<&'a FrameCloud> for CloudView<'a> {
    fn from(cloud: &'a FrameCloud) -> Self {
        cloud.view()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_raw_cloud_reads_its_records_where_they_are() {
        let points = [[1.0f32, 2.0, 3.0], [f32::NAN, 0.0, 0.5], [-1.0, -2.0, 4.0], [0.0; 3]];
        // A 7-byte header before the records, a spare byte after: the range picks the records.
        let mut bytes = vec![7u8; 7];
        for p in &points {
            for v in p {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
            bytes.extend_from_slice(&[1, 2, 3, 4]);
        }
        bytes.push(9);
        let shared: SharedBytes = Arc::new(bytes);
        let raw = RawCloud::new(shared.clone(), 7..71, 2, 2, PointLayout::XYZ_RGB).unwrap();
        let frame = FrameCloud::Raw(raw.clone());
        assert_eq!((frame.width(), frame.height(), frame.len()), (2, 2, 4));
        let own = FrameCloud::Points(PointCloud::organised(2, 2, points.to_vec()).unwrap());
        let bits = |c: &FrameCloud| c.to_points().points.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
        assert_eq!(bits(&frame), bits(&own));
        assert_eq!(frame.view().get(2), Some([-1.0, -2.0, 4.0]));
        // Too few bytes for the layout asked for: refused, not read past.
        assert!(matches!(
            RawCloud::new(shared.clone(), 7..71, 3, 2, PointLayout::XYZ_RGB),
            Err(CloudError::ShortData { points: 6, .. })
        ));
        assert!(RawCloud::new(shared, 70..200, 1, 1, PointLayout::XYZ_RGB).is_err(), "a range past the bytes");
        assert!(format!("{raw:?}").contains("bytes: 64"));
    }
}
