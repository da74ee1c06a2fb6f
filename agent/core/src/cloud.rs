//! A point cloud as a depth sensor delivers it.

use thiserror::Error;

/// Points in one frame, stored as `f32` triples (metres) in the sensor's frame unless a
/// caller says otherwise. An organised cloud has `height > 1` and `width * height` points in
/// row-major order (index = v * width + u), as a 640x480 D435 frame; an unorganised cloud has
/// `height == 1`. Invalid returns stay in place (NaN, inf, or exactly (0, 0, 0), as
/// librealsense writes for no depth) so the layout is kept; consumers drop them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Columns (pixels per row) of an organised cloud; the number of points when unorganised.
    pub width: u32,
    /// Rows of an organised cloud; 1 when unorganised.
    pub height: u32,
    /// x, y, z of every point, m, row-major; invalid returns kept in place.
    pub points: Vec<[f32; 3]>,
}

/// Why points cannot be made into a [`PointCloud`].
#[derive(Debug, Error, PartialEq, Eq)]
pub enum CloudError {
    /// An organised cloud's `width * height` differs from the number of points given.
    #[error("cloud layout {width}x{height} needs {expected} points but has {actual}")]
    LayoutMismatch {
        /// Columns asked for.
        width: u32,
        /// Rows asked for.
        height: u32,
        /// `width * height`, the points that layout needs.
        expected: u64,
        /// Points given.
        actual: usize,
    },
    /// A driver's point records cannot hold x, y and z where their layout says.
    #[error("a point record of {stride} bytes cannot hold 4-byte x, y, z at offsets {offsets:?}")]
    BadLayout {
        /// Bytes per record.
        stride: usize,
        /// Byte offsets of x, y, z.
        offsets: [usize; 3],
    },
    /// Fewer bytes than the points need.
    #[error("{points} points of {stride} bytes need more than the {bytes} bytes given")]
    ShortData {
        /// Points asked for.
        points: usize,
        /// Bytes per point record.
        stride: usize,
        /// Bytes given.
        bytes: usize,
    },
}

impl PointCloud {
    /// An unorganised cloud.
    pub fn unorganised(points: Vec<[f32; 3]>) -> Self {
        let width = u32::try_from(points.len()).unwrap_or(u32::MAX);
        Self { width, height: 1, points }
    }

    /// An organised cloud; the layout must match the number of points.
    pub fn organised(width: u32, height: u32, points: Vec<[f32; 3]>) -> Result<Self, CloudError> {
        let expected = u64::from(width) * u64::from(height);
        if expected != points.len() as u64 {
            return Err(CloudError::LayoutMismatch { width, height, expected, actual: points.len() });
        }
        Ok(Self { width, height, points })
    }

    /// Number of points, invalid returns included.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when the cloud holds no points at all (valid or not).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// True for a cloud laid out as an image (`height > 1`), where a point's index says its pixel.
    pub fn is_organised(&self) -> bool {
        self.height > 1
    }

    /// True for a point a sensor really measured.
    #[inline]
    pub fn is_valid_point(p: &[f32; 3]) -> bool {
        p[0].is_finite() && p[1].is_finite() && p[2].is_finite() && (p[0] != 0.0 || p[1] != 0.0 || p[2] != 0.0)
    }

    /// Number of points a sensor really measured (see [`PointCloud::is_valid_point`]).
    pub fn valid_count(&self) -> usize {
        self.points.iter().filter(|p| Self::is_valid_point(p)).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validity_rules() {
        assert!(PointCloud::is_valid_point(&[0.0, 0.0, 0.5]));
        assert!(!PointCloud::is_valid_point(&[0.0, 0.0, 0.0]));
        assert!(!PointCloud::is_valid_point(&[f32::NAN, 0.0, 1.0]));
        assert!(!PointCloud::is_valid_point(&[f32::INFINITY, 0.0, 1.0]));
    }

    #[test]
    fn organised_layout_is_checked() {
        assert!(PointCloud::organised(2, 2, vec![[0.0; 3]; 4]).is_ok());
        assert!(matches!(PointCloud::organised(2, 2, vec![[0.0; 3]; 3]), Err(CloudError::LayoutMismatch { .. })));
    }
}
