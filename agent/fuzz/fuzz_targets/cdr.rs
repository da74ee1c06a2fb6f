//! Every ROS 2 message legi decodes, and a decoded PointCloud2 into a cloud.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    legi_ros2::fuzz::decode_all(data);
});
