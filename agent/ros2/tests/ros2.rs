//! legi's ROS 2 messages against rosbags' (golden files from `tests/python/ros2_golden.py`),
//! and bad input.

// A failed unwrap in a test's helper is the test failing, as it should.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use legi_core::{FrameCloud, PointCloud, PointLayout, SharedBytes};
use legi_ros2::cdr::{decode, encode};
use legi_ros2::cloud::{frame_cloud, from_depth_image, from_point_cloud2};
use legi_ros2::msg::*;
use legi_ros2::Ros2Error;
use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn golden(name: &str) -> Vec<u8> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header { stamp: Time { sec, nanosec }, frame_id: frame.into() }
}

/// The messages the golden script writes, built here.
fn pose() -> Pose {
    Pose { position: Point { x: 0.45, y: -0.35, z: -0.2 }, orientation: Quaternion::default() }
}

fn twist() -> Twist {
    Twist { linear: Vector3 { x: 0.02, y: -0.01, z: 0.005 }, angular: Vector3 { x: 0.01, y: -0.03, z: 0.05 } }
}

fn joint_state() -> JointState {
    let names = ["AR", "BR", "CR", "CL", "BL", "AL"]
        .iter()
        .flat_map(|l| ["coxa", "coxat", "femur", "tibia", "tarsus"].map(|j| format!("{l}_{j}_joint")))
        .collect();
    let k = |f: fn(f64) -> f64| (0..30).map(|i| f(i as f64)).collect::<Vec<_>>();
    JointState {
        header: header(1734480000, 10000000, ""),
        name: names,
        position: k(|i| 0.01 * i - 0.15),
        velocity: k(|i| 0.001 * i),
        effort: k(|i| 37.5 * i - 500.0),
    }
}

fn image() -> Image<'static> {
    let data: Vec<u8> = (0..48u16).flat_map(|i| (i * 25 + 300).to_le_bytes()).collect();
    Image {
        header: header(1734480000, 250000000, "camera_depth_optical_frame"),
        height: 6,
        width: 8,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: 16,
        data: Bytes(Cow::Owned(data)),
    }
}

fn camera_info() -> CameraInfo {
    CameraInfo {
        header: header(1734480000, 250000000, "camera_depth_optical_frame"),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [337.2096, 0.0, 320.0, 0.0, 432.9715, 240.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [337.2096, 0.0, 320.0, 0.0, 0.0, 432.9715, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

#[test]
fn legis_encoder_writes_rosbags_bytes_and_its_decoder_reads_them_back() {
    assert_eq!(encode(&pose()), golden("pose.cdr"));
    assert_eq!(encode(&Int8 { data: -2 }), golden("int8.cdr"));
    assert_eq!(encode(&joint_state()), golden("joint_state.cdr"));
    assert_eq!(encode(&image()), golden("image.cdr"));
    assert_eq!(encode(&camera_info()), golden("camera_info.cdr"));
    assert_eq!(encode(&twist()), golden("twist.cdr"));
    assert_eq!(decode::<Twist>(&golden("twist.cdr")), Ok(twist()));
    assert_eq!(decode::<Pose>(&golden("pose.cdr")), Ok(pose()));
    assert_eq!(decode::<Int8>(&golden("int8.cdr")), Ok(Int8 { data: -2 }));
    assert_eq!(decode::<JointState>(&golden("joint_state.cdr")), Ok(joint_state()));
    assert_eq!(decode::<CameraInfo>(&golden("camera_info.cdr")), Ok(camera_info()));
    let bytes = golden("image.cdr");
    assert_eq!(decode::<Image>(&bytes), Ok(image()));
    // The cloud: decoded, then encoded again to the same bytes.
    let bytes = golden("point_cloud2.cdr");
    let cloud: PointCloud2 = decode(&bytes).unwrap();
    assert!(matches!(cloud.data.0, Cow::Borrowed(_)), "the cloud's data is borrowed, not copied");
    assert_eq!((cloud.width, cloud.height, cloud.point_step, cloud.row_step), (80, 60, 16, 1280));
    assert_eq!(cloud.fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["x", "y", "z", "rgb"]);
    assert_eq!(encode(&cloud), bytes);
}

#[test]
fn openshcs_body_pose_twist_is_roll_pitch_yaw_about_fixed_axes() {
    use nalgebra::{Matrix3, Vector3 as V};
    let t = twist();
    let iso = t.as_body_pose().unwrap();
    assert_eq!(iso.translation.vector, V::new(0.02, -0.01, 0.005));
    // OpenSHC's quaternionToEulerAngles: Eigen's eulerAngles(2, 1, 0) reversed, so the rotation
    // is Rz(yaw) Ry(pitch) Rx(roll).
    let (r, p, y) = (0.01f64, -0.03f64, 0.05f64);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, r.cos(), -r.sin(), 0.0, r.sin(), r.cos());
    let ry = Matrix3::new(p.cos(), 0.0, p.sin(), 0.0, 1.0, 0.0, -p.sin(), 0.0, p.cos());
    let rz = Matrix3::new(y.cos(), -y.sin(), 0.0, y.sin(), y.cos(), 0.0, 0.0, 0.0, 1.0);
    assert!((iso.rotation.to_rotation_matrix().into_inner() - rz * ry * rx).norm() < 1e-12);
    let bad = Twist { angular: Vector3 { x: f64::NAN, ..t.angular }, ..t };
    assert_eq!(bad.as_body_pose(), None);
}

#[test]
fn the_type_hashes_are_those_rosbags_computes() {
    let text = String::from_utf8(golden("hashes.json")).unwrap();
    let hashes: std::collections::BTreeMap<String, String> = serde_json::from_str(&text).unwrap();
    let ours = [
        (Pose::TYPE_NAME, Pose::TYPE_HASH),
        (Int8::TYPE_NAME, Int8::TYPE_HASH),
        (JointState::TYPE_NAME, JointState::TYPE_HASH),
        (PointCloud2::TYPE_NAME, PointCloud2::TYPE_HASH),
        (Image::TYPE_NAME, Image::TYPE_HASH),
        (CameraInfo::TYPE_NAME, CameraInfo::TYPE_HASH),
        (Twist::TYPE_NAME, Twist::TYPE_HASH),
    ];
    assert_eq!(hashes.len(), ours.len());
    for (name, hash) in ours {
        assert_eq!(hashes.get(name).map(String::as_str), Some(hash), "{name}");
    }
}

fn shared(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/clouds").join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIP: {} not found (../shared is beside a developer's checkout only)", p.display());
        None
    }
}

#[test]
fn the_golden_cloud_is_every_eighth_pixel_of_the_shared_frame() {
    let bytes = golden("point_cloud2.cdr");
    let pc = from_point_cloud2(&decode(&bytes).unwrap()).unwrap();
    assert_eq!((pc.width, pc.height, pc.points.len()), (80, 60, 4800));
    let Some(path) = shared("synthetic_d435_box.pcd") else { return };
    let frame = legi_perception_free_pcd(&path);
    for v in 0..60 {
        for u in 0..80 {
            let a = pc.points[v * 80 + u];
            let b = frame[(v * 8) * 640 + u * 8];
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "({u}, {v}): {a:?} vs {b:?}");
        }
    }
}

/// The shared synthetic frames' points (binary PCD, x y z float32), read here without
/// legi's PCD reader so the two paths stay independent.
fn legi_perception_free_pcd(path: &Path) -> Vec<[f32; 3]> {
    let data = std::fs::read(path).unwrap();
    let marker = b"DATA binary\n";
    let at = data.windows(marker.len()).position(|w| w == marker).unwrap() + marker.len();
    data[at..]
        .chunks_exact(12)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
            [f(0), f(4), f(8)]
        })
        .collect()
}

/// A cloud of `points` with x, y, z at `offsets` in points of `step` bytes, float32.
fn cloud(points: &[[f32; 3]], width: u32, offsets: [u32; 3], step: u32, big_endian: bool) -> PointCloud2<'static> {
    let mut data = vec![0u8; points.len() * step as usize];
    for (p, chunk) in points.iter().zip(data.chunks_exact_mut(step as usize)) {
        for (v, o) in p.iter().zip(offsets) {
            let b = if big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
            chunk[o as usize..o as usize + 4].copy_from_slice(&b);
        }
    }
    let fields = ["x", "y", "z"]
        .iter()
        .zip(offsets)
        .map(|(n, o)| PointField { name: (*n).into(), offset: o, datatype: PointField::FLOAT32, count: 1 })
        .collect();
    PointCloud2 {
        header: Header::default(),
        height: points.len() as u32 / width,
        width,
        fields,
        is_bigendian: big_endian,
        point_step: step,
        row_step: step * width,
        data: Bytes(Cow::Owned(data)),
        is_dense: false,
    }
}

#[test]
fn any_field_layout_either_byte_order_ordered_or_not() {
    let pts = [[0.1, 0.2, 1.0], [f32::NAN, 0.0, 1.0], [0.0, 0.0, 0.0], [0.3, -0.1, 2.0]];
    // z first, padding between: an unordered cloud drops NaN and (0,0,0).
    for be in [false, true] {
        let pc = from_point_cloud2(&cloud(&pts, 4, [8, 12, 0], 20, be)).unwrap();
        assert_eq!(pc.points, vec![[0.1, 0.2, 1.0], [0.3, -0.1, 2.0]], "big endian {be}");
        assert_eq!((pc.width, pc.height), (2, 1));
    }
    // Ordered 2x2: every point kept in place.
    let pc = from_point_cloud2(&cloud(&pts, 2, [0, 4, 8], 16, false)).unwrap();
    assert_eq!((pc.width, pc.height), (2, 2));
    assert_eq!(pc.points[3], [0.3, -0.1, 2.0]);
    assert!(pc.points[1][0].is_nan());
    // float64 coordinates.
    let mut c = cloud(&[[0.0; 3]], 1, [0, 8, 16], 24, false);
    let mut d = Vec::new();
    for v in [0.5f64, -0.25, 1.5] {
        d.extend(v.to_le_bytes());
    }
    c.data = Bytes(Cow::Owned(d));
    for f in &mut c.fields {
        f.datatype = PointField::FLOAT64;
    }
    assert_eq!(from_point_cloud2(&c).unwrap().points, vec![[0.5, -0.25, 1.5]]);
}

fn bits(points: &[[f32; 3]]) -> Vec<u32> {
    points.iter().flat_map(|p| p.map(f32::to_bits)).collect()
}

fn received(msg: &PointCloud2<'_>) -> Result<FrameCloud, Ros2Error> {
    let payload: SharedBytes = Arc::new(encode(msg));
    frame_cloud(payload)
}

#[test]
fn a_received_realsense_cloud_is_read_in_its_payload_with_the_points_decoding_gives() {
    let bytes = golden("point_cloud2.cdr");
    let decoded = from_point_cloud2(&decode(&bytes).unwrap()).unwrap();
    let payload: SharedBytes = Arc::new(bytes);
    let FrameCloud::Raw(raw) = frame_cloud(payload).unwrap() else { panic!("realsense's layout is read in place") };
    assert_eq!(raw.layout(), PointLayout::XYZ_RGB);
    let frame = FrameCloud::Raw(raw);
    assert_eq!((frame.width(), frame.height(), frame.len()), (80, 60, 4800));
    assert_eq!(bits(&frame.to_points().points), bits(&decoded.points), "bit for bit, invalid returns in place");
}

#[test]
fn clouds_that_cannot_be_read_in_place_are_decoded_and_bad_ones_refused() {
    let pts = [[0.1, 0.2, 1.0], [f32::NAN, 0.0, 1.0], [0.0, 0.0, 0.0], [0.3, -0.1, 2.0]];
    // Little endian, any offsets: in place, ordered or not (an unordered one keeps its invalid
    // returns, which perception drops).
    for width in [2, 4] {
        let c = received(&cloud(&pts, width, [8, 12, 0], 20, false)).unwrap();
        assert!(matches!(c, FrameCloud::Raw(_)), "width {width}");
        assert_eq!(bits(&c.to_points().points), bits(&pts));
    }
    // Big endian, or rows with padding: decoded, as from_point_cloud2 does.
    let be = cloud(&pts, 2, [0, 4, 8], 16, true);
    let mut padded = cloud(&pts, 2, [0, 4, 8], 16, false);
    let mut data = Vec::new();
    for row in padded.data.0.chunks_exact(32) {
        data.extend_from_slice(row);
        data.extend_from_slice(&[0; 8]);
    }
    (padded.row_step, padded.data) = (40, Bytes(Cow::Owned(data)));
    for c in [be, padded] {
        let FrameCloud::Points(p) = received(&c).unwrap() else { panic!("decoded: {c:?}") };
        let d = from_point_cloud2(&c).unwrap();
        assert_eq!((p.width, p.height, bits(&p.points)), (d.width, d.height, bits(&d.points)));
    }
    // Short data, and a field past the point: refused either way.
    let mut short = cloud(&pts, 2, [0, 4, 8], 16, false);
    short.data.0.to_mut().truncate(40);
    assert!(matches!(received(&short), Err(Ros2Error::Cloud(_))));
    let mut past = cloud(&pts, 2, [0, 4, 8], 16, false);
    past.fields[2].offset = 14;
    assert!(matches!(received(&past), Err(Ros2Error::Cloud(_))));
    // No points at all.
    let mut empty = cloud(&pts, 2, [0, 4, 8], 16, false);
    empty.width = 0;
    assert_eq!(received(&empty).unwrap().len(), 0);
    assert_eq!(
        received(&cloud(&[], 1, [0, 4, 8], 16, false)).unwrap().to_points().into_owned(),
        PointCloud { width: 0, height: 1, points: Vec::new() }
    );
}

/// Found by the fuzzer (`agent/fuzz`, target cdr): a cloud of width 0 whose rows reach past its
/// data read out of bounds. No points is no points, whatever the rows say; and header fields
/// near u32::MAX cannot overflow the size check.
#[test]
fn a_cloud_of_no_width_or_huge_rows_is_empty_or_refused_not_a_panic() {
    let mut c = cloud(&[[0.1, 0.2, 0.3]; 4], 2, [0, 4, 8], 16, false);
    (c.width, c.height, c.row_step) = (0, 3, 40_000);
    let pc = from_point_cloud2(&c).unwrap();
    assert!(pc.points.is_empty());
    let mut c = cloud(&[[0.1, 0.2, 0.3]; 4], 2, [0, 4, 8], 16, false);
    (c.width, c.height, c.row_step, c.point_step) = (u32::MAX, u32::MAX, u32::MAX, 16);
    assert!(from_point_cloud2(&c).is_err(), "rows shorter than width x step");
    (c.width, c.row_step) = (1, u32::MAX);
    assert!(from_point_cloud2(&c).is_err(), "4e18 bytes needed, 64 there");
}

#[test]
fn a_big_endian_payload_decodes_like_the_little_endian_one() {
    // Pose in big-endian CDR: header 00 00, then every f64 byte-swapped.
    let le = golden("pose.cdr");
    let mut be = vec![0, 0, 0, 0];
    for c in le[4..].chunks_exact(8) {
        be.extend(c.iter().rev());
    }
    assert_eq!(decode::<Pose>(&be), Ok(pose()));
}

#[test]
fn bad_clouds_and_payloads_are_typed_errors() {
    let pts = [[0.1f32, 0.2, 1.0]; 4];
    let mut c = cloud(&pts, 4, [0, 4, 8], 16, false);
    c.fields.retain(|f| f.name != "y");
    let e = from_point_cloud2(&c).unwrap_err();
    assert!(matches!(&e, Ros2Error::Cloud(d) if d.contains("no 'y' field")), "{e}");
    let mut c = cloud(&pts, 4, [0, 4, 8], 16, false);
    c.fields[2].offset = 14;
    assert!(from_point_cloud2(&c).unwrap_err().to_string().contains("past point_step"));
    let mut c = cloud(&pts, 4, [0, 4, 8], 16, false);
    c.fields[0].datatype = PointField::UINT16;
    assert!(from_point_cloud2(&c).unwrap_err().to_string().contains("datatype 4"));
    let mut c = cloud(&pts, 2, [0, 4, 8], 16, false);
    c.data.0.to_mut().truncate(40);
    assert!(from_point_cloud2(&c).unwrap_err().to_string().contains("needs 64 bytes of data, has 40"));
    let mut c = cloud(&pts, 4, [0, 4, 8], 16, false);
    c.row_step = 10;
    assert!(from_point_cloud2(&c).unwrap_err().to_string().contains("row_step"));

    assert_eq!(decode::<Pose>(&[0, 1]), Err(Ros2Error::NoHeader(2)));
    assert_eq!(decode::<Pose>(&[0, 7, 0, 0, 1, 2]), Err(Ros2Error::Encapsulation(0, 7)));
    // Every truncation of every golden message is an error, never a panic.
    for name in ["pose.cdr", "joint_state.cdr", "point_cloud2.cdr", "image.cdr", "camera_info.cdr", "twist.cdr"] {
        let bytes = golden(name);
        for n in (0..bytes.len()).step_by(1 + bytes.len() / 400) {
            let cut = &bytes[..n];
            let any_ok = match name {
                "pose.cdr" => decode::<Pose>(cut).is_ok(),
                "joint_state.cdr" => decode::<JointState>(cut).is_ok(),
                "point_cloud2.cdr" => decode::<PointCloud2>(cut).is_ok(),
                "image.cdr" => decode::<Image>(cut).is_ok(),
                "twist.cdr" => decode::<Twist>(cut).is_ok(),
                _ => decode::<CameraInfo>(cut).is_ok(),
            };
            assert!(!any_ok, "{name} cut to {n} bytes decoded");
        }
    }
}

#[test]
fn a_depth_image_becomes_an_ordered_cloud_through_k() {
    let mut info = camera_info();
    info.width = 8;
    info.height = 6;
    info.k = [4.0, 0.0, 4.0, 0.0, 3.0, 3.0, 0.0, 0.0, 1.0];
    let mut img = image();
    // No depth at pixel (2, 1).
    img.data.0.to_mut()[2 * (8 + 2)..2 * (8 + 2) + 2].copy_from_slice(&0u16.to_le_bytes());
    let pc = from_depth_image(&img, &info).unwrap();
    assert_eq!((pc.width, pc.height), (8, 6));
    // Pixel (u, v) = (7, 5): depth (5*8+7)*25+300 = 1475 mm.
    let p = pc.points[5 * 8 + 7];
    let z = 1.475f64;
    assert!(
        (p[2] as f64 - z).abs() < 1e-6
            && (p[0] as f64 - 3.0 * z / 4.0).abs() < 1e-6
            && (p[1] as f64 - 2.0 * z / 3.0).abs() < 1e-6,
        "{p:?}"
    );
    assert!(pc.points[8 + 2][2].is_nan());
    info.width = 640;
    assert!(from_depth_image(&img, &info).unwrap_err().to_string().contains("camera_info is for 640x6"));
    img.encoding = "rgb8".into();
    info.width = 8;
    assert!(from_depth_image(&img, &info).unwrap_err().to_string().contains("'rgb8'"));
}

proptest::proptest! {
    // Seeded: the same cases on every run, so a failure reproduces.
    #![proptest_config(proptest::test_runner::Config { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..Default::default() })]
    #[test]
    fn no_payload_panics_any_decoder(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..600)) {
        let _ = decode::<Pose>(&bytes);
        let _ = decode::<JointState>(&bytes);
        let _ = decode::<CameraInfo>(&bytes);
        if let Ok(c) = decode::<PointCloud2>(&bytes) {
            let _ = from_point_cloud2(&c);
        }
        if let Ok(FrameCloud::Raw(r)) = frame_cloud(Arc::new(bytes.clone())) {
            let _ = r.view().to_vec();
        }
        if let Ok(i) = decode::<Image>(&bytes) {
            let _ = from_depth_image(&i, &camera_info());
        }
    }
}

mod keys {
    use legi_ros2::attachment::{gid_of_token, Attachment};
    use legi_ros2::keys::*;
    use legi_ros2::msg::*;
    use legi_ros2::Ros2Error;

    #[test]
    fn data_keys_as_rmw_zenoh_and_the_bridge_write_them() {
        let k = TopicKey::of::<Pose>("/syropod_manipulation/primary_tip_pose", Distro::Jazzy).unwrap();
        assert_eq!(
            k.data_key(KeyStyle::RmwZenoh, 0).unwrap(),
            "0/syropod_manipulation/primary_tip_pose/geometry_msgs::msg::dds_::Pose_/RIHS01_d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa"
        );
        assert_eq!(k.data_key(KeyStyle::Bridge, 0).unwrap(), "syropod_manipulation/primary_tip_pose");
        let k = TopicKey::of::<JointState>("/joint_states", Distro::Humble).unwrap();
        assert_eq!(
            k.data_key(KeyStyle::RmwZenoh, 7).unwrap(),
            "7/joint_states/sensor_msgs::msg::dds_::JointState_/TypeHashNotSupported"
        );
        let k = TopicKey::of::<PointCloud2>("/camera/camera/depth/color/points", Distro::Jazzy).unwrap();
        assert_eq!(
            k.data_key(KeyStyle::RmwZenoh, 0).unwrap(),
            "0/camera/camera/depth/color/points/sensor_msgs::msg::dds_::PointCloud2_/RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5"
        );
        for bad in ["joint_states", "/", "/a//b", "/a b", "/a/*"] {
            assert!(matches!(TopicKey::of::<Int8>(bad, Distro::Jazzy), Err(Ros2Error::Key(_))), "{bad}");
        }
        assert!(dds_type_name("Pose").is_err());
        assert!("iron".parse::<Distro>().is_err());
    }

    #[test]
    fn a_sample_of_another_type_hash_is_a_mismatch_naming_both() {
        let k = TopicKey::of::<JointState>("/joint_states", Distro::Jazzy).unwrap();
        assert_eq!(k.check_received(&k.data_key(KeyStyle::RmwZenoh, 0).unwrap(), 0), Ok(()));
        assert_eq!(k.check_received("joint_states", 0), Ok(()));
        let other = "0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_0000000000000000000000000000000000000000000000000000000000000000";
        let e = k.check_received(other, 0).unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, Ros2Error::TypeMismatch { .. }), "{e}");
        assert!(text.contains(JointState::TYPE_HASH) && text.contains("RIHS01_0000"), "{text}");
    }

    #[test]
    fn liveliness_tokens_and_qos_as_rmw_zenoh_writes_them() {
        assert_eq!(Qos::DEFAULT.keyexpr(), "::,10:,:,:,,");
        assert_eq!(Qos::SENSOR_DATA.keyexpr(), "2::,5:,:,:,,");
        assert_eq!(Qos { reliable: true, transient_local: true, depth: 1 }.keyexpr(), ":1:,1:,:,:,,");
        let node = NodeIdentity {
            domain: 0,
            zid: "1234567890abcdef".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "legi".into(),
        };
        assert_eq!(node.node_token(), "@ros2_lv/0/1234567890abcdef/0/0/NN/%/%/legi");
        let k = TopicKey::of::<Pose>("/syropod_manipulation/primary_tip_pose", Distro::Jazzy).unwrap();
        assert_eq!(
            node.entity_token(EntityKind::Publisher, 10, &k, Qos::DEFAULT).unwrap(),
            "@ros2_lv/0/1234567890abcdef/0/10/MP/%/%/legi/%syropod_manipulation%primary_tip_pose/geometry_msgs::msg::dds_::Pose_/RIHS01_d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa/::,10:,:,:,,"
        );
        let k = TopicKey::of::<JointState>("/joint_states", Distro::Jazzy).unwrap();
        let ns = NodeIdentity { namespace: "/robots/r1".into(), ..node };
        assert_eq!(
            ns.entity_token(EntityKind::Subscription, 3, &k, Qos::SENSOR_DATA).unwrap(),
            "@ros2_lv/0/1234567890abcdef/0/3/MS/%/%robots%r1/legi/%joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e/2::,5:,:,:,,"
        );
    }

    #[test]
    fn the_attachment_is_33_bytes_little_endian_with_a_gid_of_16() {
        let gid =
            gid_of_token("@ros2_lv/0/1234567890abcdef/0/10/MP/%/%/legi/%t/std_msgs::msg::dds_::Int8_/x/::,10:,:,:,,");
        let a = Attachment { sequence_number: 1, source_timestamp_ns: 0x0102_0304_0506_0708, gid };
        let b = a.to_bytes();
        assert_eq!(b.len(), 33);
        assert_eq!(&b[..17], &[1, 0, 0, 0, 0, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, 16]);
        assert_eq!(&b[17..], &gid);
        assert_eq!(Attachment::from_bytes(&b), Ok(a));
        assert_ne!(gid, gid_of_token("another token"));
        assert!(Attachment::from_bytes(&b[..32]).is_err());
        let mut wrong = b;
        wrong[16] = 15;
        assert!(Attachment::from_bytes(&wrong).unwrap_err().to_string().contains("GID length 15"));
    }
}

mod config {
    use legi_ros2::config::RosConfig;
    use std::path::Path;

    #[test]
    fn the_listed_defaults_are_the_defaults_and_bad_files_say_what_is_wrong() {
        let listed = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/ros.toml");
        assert_eq!(RosConfig::load(&listed).unwrap(), RosConfig::default());
        let dir = std::env::temp_dir().join(format!("legi-ros-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (text, says) in [
            ("distro = \"iron\"", "unknown ROS 2 distro"),
            ("key_style = \"dds\"", "key_style 'dds'"),
            ("stale_periods = 0", "stale_periods"),
            ("[joints]\nAR_knee_joint = { sign = 1 }", "'AR_knee_joint' is not a joint"),
            ("[joints]\nAR_coxa_joint = { sign = 2 }", "sign must be 1 or -1"),
            ("[topics]\nodom = \"/odom\"", "unknown field"),
        ] {
            let f = dir.join("bad.toml");
            std::fs::write(&f, text).unwrap();
            let e = RosConfig::load(&f).unwrap_err();
            assert!(e.contains(says), "{text}: {e}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_joints_sign_and_offset_map_the_drivers_reading_both_ways() {
        use legi_core::{JointId, LegId};
        use legi_ros2::joints::{joint_state_msg, robot_state};
        let mut cfg = RosConfig::default();
        cfg.joints.insert("BL_femur_joint".into(), legi_ros2::config::JointMapping { sign: -1.0, offset: 0.25 });
        let mut state = legi_core::RobotState::default();
        state.joints[LegId::BL.index()][JointId::Femur.index()].position = 0.75;
        state.joints[LegId::BL.index()][JointId::Femur.index()].effort_ma = 300.0;
        let msg = joint_state_msg(&state, &cfg, 1.5);
        let i = msg.name.iter().position(|n| n == "BL_femur_joint").unwrap();
        assert_eq!((msg.position[i], msg.effort[i]), (-0.5, -300.0));
        assert_eq!(robot_state(&msg, &cfg, 0.0).unwrap().joints, state.joints);
        // A missing joint and mismatched arrays are named.
        let mut short = msg.clone();
        short.name.remove(i);
        short.position.remove(i);
        short.velocity.remove(i);
        short.effort.remove(i);
        assert!(robot_state(&short, &cfg, 0.0).unwrap_err().to_string().contains("no BL_femur_joint"));
        let mut bad = msg;
        bad.effort.pop();
        assert!(robot_state(&bad, &cfg, 0.0).unwrap_err().to_string().contains("29 effort values"));
    }
}

mod bags {
    use legi_ros2::bag::{clouds, topics};
    use legi_ros2::Ros2Error;

    #[test]
    fn what_is_not_a_bag_is_a_typed_error() {
        let dir = std::env::temp_dir().join(format!("legi-notbag-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = topics(&dir).unwrap_err();
        assert!(matches!(&e, Ros2Error::Bag(d) if d.contains("no .mcap file")), "{e}");
        let f = dir.join("x.mcap");
        std::fs::write(&f, b"not an mcap at all").unwrap();
        let e = clouds(&f, None).unwrap_err().to_string();
        assert!(e.contains("x.mcap"), "{e}");
        // A real magic and nothing after it: truncated, not a panic.
        std::fs::write(&f, b"\x89MCAP0\r\n\x01\x02").unwrap();
        assert!(matches!(clouds(&f, None), Err(Ros2Error::Bag(_))));
        assert!(topics(&dir.join("absent.mcap")).unwrap_err().to_string().contains("cannot read"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
