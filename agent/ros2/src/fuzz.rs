//! One entry for the fuzzer (`agent/fuzz`, target `cdr`) and its corpus replay test: the same
//! bytes through every decoder legi has, and a decoded cloud or depth image into points (a
//! cloud also read in place).

use crate::cdr::decode;
use crate::msg::{CameraInfo, Image, Int8, JointState, PointCloud2, Pose};

/// Decodes `payload` as every message type; any that decodes as a cloud or a depth image is
/// also turned into points (a depth image with a camera_info decoded from the same bytes).
/// Errors are the expected outcome for most inputs: this only has to return.
pub fn decode_all(payload: &[u8]) {
    let _ = decode::<Pose>(payload);
    let _ = decode::<Int8>(payload);
    let _ = decode::<JointState>(payload);
    if let Ok(cloud) = decode::<PointCloud2<'_>>(payload) {
        let mut out = legi_core::PointCloud::unorganised(Vec::new());
        let _ = crate::cloud::read_point_cloud2(&cloud, &mut out);
        // Read in place, every point (the view's bounds are checked once, when made).
        if let Ok(frame) = crate::cloud::frame_cloud(std::sync::Arc::new(payload.to_vec())) {
            let _ = frame.view().iter().count();
        }
    }
    let info = decode::<CameraInfo>(payload);
    if let (Ok(image), Ok(info)) = (decode::<Image<'_>>(payload), info) {
        let _ = crate::cloud::from_depth_image(&image, &info);
    }
}
