//! A cloud's points as their consumers read them, wherever they are stored: legi's own packed
//! `[f32; 3]` triples, or the bytes a driver sent (a ROS 2 `PointCloud2`'s data, x y z at
//! fixed offsets of every point's record), so a frame is read where it arrived, not copied
//! into a second layout first.

use crate::cloud::{CloudError, PointCloud};

/// Where x, y and z sit in a driver's point record: little-endian `f32` at these byte
/// offsets of every `stride` bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PointLayout {
    /// Bytes from one point's record to the next (a `PointCloud2`'s `point_step`).
    pub stride: usize,
    /// Byte offsets of x, y and z within a record.
    pub offsets: [usize; 3],
}

impl PointLayout {
    /// realsense2_camera's `x y z rgb` float32 records: 16 bytes, x at 0, y at 4, z at 8.
    pub const XYZ_RGB: PointLayout = PointLayout { stride: 16, offsets: [0, 4, 8] };

    /// Checks that every coordinate fits in its record.
    pub fn check(&self) -> Result<(), CloudError> {
        if self.stride == 0 || self.offsets.iter().any(|&o| o.checked_add(4).is_none_or(|end| end > self.stride)) {
            return Err(CloudError::BadLayout { stride: self.stride, offsets: self.offsets });
        }
        Ok(())
    }
}

/// Points in a driver's records: whole records only, every coordinate inside its record
/// (checked when made, so reading a point cannot fail).
#[derive(Debug, Clone, Copy)]
pub struct StridedPoints<'a> {
    bytes: &'a [u8],
    layout: PointLayout,
}

impl<'a> StridedPoints<'a> {
    /// The first `count` records of `bytes`; fails when the layout does not fit a record or
    /// the bytes hold fewer records.
    pub fn new(bytes: &'a [u8], layout: PointLayout, count: usize) -> Result<Self, CloudError> {
        layout.check()?;
        let needed = count.checked_mul(layout.stride).filter(|&n| n <= bytes.len());
        let Some(needed) = needed else {
            return Err(CloudError::ShortData { points: count, stride: layout.stride, bytes: bytes.len() });
        };
        Ok(StridedPoints { bytes: &bytes[..needed], layout })
    }

    /// The records' bytes: a whole number of `layout().stride`.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// Where x, y and z sit in a record.
    pub fn layout(&self) -> PointLayout {
        self.layout
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.bytes.len() / self.layout.stride
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// The records as `[f32; 4]` (x, y, z and the fourth field's bits), read where they lie:
    /// realsense2_camera's x y z rgb on a little-endian machine with the bytes 4-byte aligned
    /// (a received payload is; the check is the pointer's). The compiler moves these as it
    /// moves packed triples; records read byte by byte cost perception ~15 % more per frame.
    pub fn as_xyz_rgb(&self) -> Option<&'a [[f32; 4]]> {
        if self.layout != PointLayout::XYZ_RGB || cfg!(target_endian = "big") {
            return None;
        }
        bytemuck::try_cast_slice(self.bytes).ok()
    }

    /// x, y, z of one record (`record.len() == stride`).
    #[inline(always)]
    pub fn read(record: &[u8], offsets: [usize; 3]) -> [f32; 3] {
        offsets.map(|o| f32::from_le_bytes([record[o], record[o + 1], record[o + 2], record[o + 3]]))
    }
}

/// A cloud's points, borrowed, in row-major order with invalid returns in place (NaN, inf or
/// (0, 0, 0)), as [`PointCloud`] holds them.
#[derive(Debug, Clone, Copy)]
pub enum CloudView<'a> {
    /// legi's own triples.
    Packed(&'a [[f32; 3]]),
    /// A driver's records, read in place.
    Strided(StridedPoints<'a>),
}

impl<'a> CloudView<'a> {
    /// Number of points, invalid returns included.
    pub fn len(&self) -> usize {
        match self {
            CloudView::Packed(p) => p.len(),
            CloudView::Strided(s) => s.len(),
        }
    }

    /// True when the view holds no points at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Point `i`, or `None` past the end.
    #[inline]
    pub fn get(&self, i: usize) -> Option<[f32; 3]> {
        match self {
            CloudView::Packed(p) => p.get(i).copied(),
            CloudView::Strided(s) => {
                let stride = s.layout.stride;
                let record = s.bytes.get(i.checked_mul(stride)?..)?.get(..stride)?;
                Some(StridedPoints::read(record, s.layout.offsets))
            }
        }
    }

    /// Every point in order.
    pub fn iter(&self) -> impl Iterator<Item = [f32; 3]> + 'a {
        let (packed, strided) = match *self {
            CloudView::Packed(p) => (Some(p.iter().copied()), None),
            CloudView::Strided(s) => {
                let offsets = s.layout.offsets;
                (None, Some(s.bytes.chunks_exact(s.layout.stride).map(move |r| StridedPoints::read(r, offsets))))
            }
        };
        packed.into_iter().flatten().chain(strided.into_iter().flatten())
    }

    /// Calls `f` on every point in order: a loop over the slice or the records, as fast as a
    /// loop written for either (the iterator above chains both kinds).
    #[inline]
    pub fn for_each(&self, mut f: impl FnMut(&[f32; 3])) {
        match self {
            CloudView::Packed(p) => p.iter().for_each(f),
            CloudView::Strided(s) => {
                let offsets = s.layout.offsets;
                s.bytes.chunks_exact(s.layout.stride).for_each(|r| f(&StridedPoints::read(r, offsets)));
            }
        }
    }

    /// The points as legi's own triples (a copy when they are a driver's records).
    pub fn to_vec(&self) -> Vec<[f32; 3]> {
        match self {
            CloudView::Packed(p) => p.to_vec(),
            CloudView::Strided(_) => self.iter().collect(),
        }
    }
}

impl<'a> From<&'a PointCloud> for CloudView<'a> {
    fn from(cloud: &'a PointCloud) -> Self {
        CloudView::Packed(&cloud.points)
    }
}

impl<'a> From<&'a [[f32; 3]]> for CloudView<'a> {
    fn from(points: &'a [[f32; 3]]) -> Self {
        CloudView::Packed(points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn records(points: &[[f32; 3]], layout: PointLayout) -> Vec<u8> {
        let mut bytes = vec![0xAB; points.len() * layout.stride];
        for (r, p) in bytes.chunks_exact_mut(layout.stride).zip(points) {
            for (o, v) in layout.offsets.iter().zip(p) {
                r[*o..*o + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        bytes
    }

    /// The fourth record of `bytes` as x y z rgb floats.
    fn q3(bytes: &[u8]) -> [f32; 4] {
        let f = |i: usize| f32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        [f(48), f(52), f(56), f(60)]
    }

    #[test]
    fn a_strided_view_reads_the_points_a_packed_one_holds() {
        let points = vec![[1.0, -2.0, 3.5], [f32::NAN, 0.0, 1.0], [0.0; 3], [4.0, 5.0, -6.25]];
        for layout in [PointLayout::XYZ_RGB, PointLayout { stride: 20, offsets: [8, 12, 0] }] {
            let bytes = records(&points, layout);
            let view = CloudView::Strided(StridedPoints::new(&bytes, layout, points.len()).unwrap());
            let packed = CloudView::Packed(&points);
            assert_eq!(view.len(), 4);
            let bits = |v: &CloudView| v.iter().flat_map(|p| p.map(f32::to_bits)).collect::<Vec<_>>();
            assert_eq!(bits(&view), bits(&packed), "{layout:?}");
            assert_eq!(view.get(3), Some([4.0, 5.0, -6.25]));
            assert_eq!(view.get(4), None);
            assert_eq!(view.to_vec().len(), 4);
            if let CloudView::Strided(s) = view {
                // The allocator aligns a Vec's bytes far beyond 4: realsense's records as quads.
                assert_eq!(s.as_xyz_rgb().map(|q| q[3]), (layout == PointLayout::XYZ_RGB).then_some(q3(&bytes)));
                // One byte off: not aligned, no quads (the records are then read byte by byte).
                let shifted = [&[0u8][..], &bytes[..]].concat();
                let off = StridedPoints::new(&shifted[1..], layout, 4).unwrap();
                let aligned = (shifted.as_ptr() as usize + 1).is_multiple_of(4);
                assert!(off.as_xyz_rgb().is_none() || aligned);
            }
        }
    }

    #[test]
    fn layouts_and_lengths_are_checked() {
        let bytes = [0u8; 32];
        assert!(StridedPoints::new(&bytes, PointLayout::XYZ_RGB, 2).is_ok());
        assert!(matches!(
            StridedPoints::new(&bytes, PointLayout::XYZ_RGB, 3),
            Err(CloudError::ShortData { points: 3, stride: 16, bytes: 32 })
        ));
        assert!(StridedPoints::new(&bytes, PointLayout::XYZ_RGB, usize::MAX).is_err());
        for bad in [
            PointLayout { stride: 0, offsets: [0, 0, 0] },
            PointLayout { stride: 12, offsets: [0, 4, 9] },
            PointLayout { stride: 16, offsets: [usize::MAX, 4, 8] },
        ] {
            assert!(matches!(StridedPoints::new(&bytes, bad, 1), Err(CloudError::BadLayout { .. })), "{bad:?}");
        }
        // A partial record at the end is not a point.
        let view = StridedPoints::new(&bytes[..20], PointLayout::XYZ_RGB, 1).unwrap();
        assert_eq!((view.len(), view.bytes().len()), (1, 16));
    }
}
