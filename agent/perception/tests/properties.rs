//! No input, however bad, makes the pipeline or the readers panic; a driver's records read in
//! place give what the packed points give.

use legi_core::{ManualClock, PointCloud, Pose};
use legi_perception::formats::{pcd, ply};
use legi_perception::{parse_cloud, Detector, PerceptionConfig};
use proptest::prelude::*;

fn coord() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -1.0f32..1.0,
        1 => Just(0.0f32),
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(f32::MAX),
        1 => Just(-1e30f32),
        1 => any::<f32>(),
    ]
}

fn cloud() -> impl Strategy<Value = Vec<[f32; 3]>> {
    prop_oneof![
        prop::collection::vec([coord(), coord(), coord()], 0..400),
        // Many duplicates of a few points.
        (prop::collection::vec([coord(), coord(), coord()], 1..4), 1usize..300)
            .prop_map(|(base, n)| (0..n).map(|i| base[i % base.len()]).collect()),
    ]
}

fn pose() -> impl Strategy<Value = Pose> {
    prop_oneof![
        3 => Just(Pose::camera_pitched_down([0.15, 0.0, 0.25], 0.7)),
        1 => ([coord(), coord(), coord()], [coord(), coord(), coord(), coord()]).prop_map(|(t, q)| {
            Pose::new(t.map(f64::from), q.map(f64::from))
        }),
    ]
}

proptest! {
    // Seeded: the same cases on every run, so a failure reproduces.
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_clouds_give_a_detection_or_a_reason(points in cloud(), pose in pose()) {
        let mut det = Detector::new(PerceptionConfig::default()).unwrap();
        let n = points.len();
        let frame = det.detect(&PointCloud::unorganised(points), &pose, &ManualClock::new());
        prop_assert_eq!(frame.counts.input, n);
        prop_assert!(frame.counts.invalid + frame.counts.in_workspace <= n);
        // The sensor-frame config takes other paths (unbounded axes, optical-axis seed).
        let mut det = Detector::new(PerceptionConfig::sensor_frame()).unwrap();
        let _ = det.detect(&PointCloud::unorganised(vec![[0.1, 0.2, 0.5]; 3]), &pose, &ManualClock::new());
    }

    #[test]
    fn a_drivers_records_give_the_report_the_packed_points_give(points in cloud(), pose in pose()) {
        use legi_core::{CloudView, PointLayout, StridedPoints};
        let layout = PointLayout::XYZ_RGB;
        let mut bytes = vec![0xC3; points.len() * layout.stride];
        for (r, p) in bytes.chunks_exact_mut(layout.stride).zip(&points) {
            for (o, v) in layout.offsets.iter().zip(p) {
                r[*o..*o + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        let view = CloudView::Strided(StridedPoints::new(&bytes, layout, points.len()).unwrap());
        for config in [PerceptionConfig::default(), PerceptionConfig::sensor_frame()] {
            let mut det = Detector::new(config).unwrap();
            let packed = det.detect(&PointCloud::unorganised(points.clone()), &pose, &ManualClock::new());
            let strided = det.detect(view, &pose, &ManualClock::new());
            prop_assert_eq!(&strided.outcome, &packed.outcome);
            prop_assert_eq!(strided.counts, packed.counts);
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_readers(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = parse_cloud(&bytes);
        let _ = pcd::parse(&bytes);
        let _ = ply::parse(&bytes);
    }

    #[test]
    fn mutated_pcd_never_panics(
        enc in 0usize..3,
        cut in 0usize..400,
        flips in prop::collection::vec((0usize..400, any::<u8>()), 0..6),
        points in 0u32..5,
    ) {
        let data = ["ascii", "binary", "binary_compressed"][enc];
        let mut b = format!(
            "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
        ).into_bytes();
        match enc {
            0 => b.extend_from_slice(b"1 2 3 4\n5 6 7 8\n0.1 nan 3 9\n"),
            1 => b.extend((0..points * 16).map(|i| i as u8)),
            _ => {
                let raw_len = points * 16;
                b.extend_from_slice(&(raw_len + 1).to_le_bytes());
                b.extend_from_slice(&raw_len.to_le_bytes());
                b.push(raw_len.saturating_sub(1) as u8);
                b.extend((0..raw_len).map(|i| i as u8));
            }
        }
        for (at, v) in flips {
            if !b.is_empty() {
                let i = at % b.len();
                b[i] = v;
            }
        }
        b.truncate(b.len().saturating_sub(cut % (b.len() + 1)));
        let _ = pcd::parse(&b);
    }

    #[test]
    fn mutated_ply_never_panics(
        fmt in 0usize..3,
        cut in 0usize..300,
        flips in prop::collection::vec((0usize..300, any::<u8>()), 0..6),
    ) {
        let f = ["ascii", "binary_little_endian", "binary_big_endian"][fmt];
        let mut b = format!(
            "ply\nformat {f} 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        ).into_bytes();
        if fmt == 0 {
            b.extend_from_slice(b"1 2 3 4 5 6\n1 2 3 4 5 6\n1 2 3 4 5 6\n3 0 1 2\n");
        } else {
            b.extend((0..60u8).collect::<Vec<_>>());
        }
        for (at, v) in flips {
            let i = at % b.len();
            b[i] = v;
        }
        b.truncate(b.len().saturating_sub(cut % (b.len() + 1)));
        let _ = ply::parse(&b);
    }
}
