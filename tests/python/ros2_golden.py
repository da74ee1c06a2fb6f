"""Writes the ROS 2 golden messages legi's CDR codec is tested against, with rosbags (a
serializer no one here wrote): one file per message, the CDR exactly as a ROS 2 publisher
sends it (4-byte encapsulation header, then little-endian CDR), and `hashes.json` with the
RIHS01 type hashes of the types used (ROS 2 Jazzy's type store).

    python3 tests/python/ros2_golden.py SHARED_CLOUD.pcd OUT_DIR

The PointCloud2 is an ordered 80x60 cloud: every 8th column and row of a shared synthetic
D435 frame (x y z float32), with an rgb field as realsense2_camera adds it.
"""

import json
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
LEGS = ["AR", "BR", "CR", "CL", "BL", "AL"]
JOINTS = ["coxa", "coxat", "femur", "tibia", "tarsus"]
TYPES = [
    "geometry_msgs/msg/Pose",
    "std_msgs/msg/Int8",
    "sensor_msgs/msg/JointState",
    "sensor_msgs/msg/PointCloud2",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "geometry_msgs/msg/Twist",
]


def header(sec, nanosec, frame):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame)


def read_pcd_xyz(path):
    """An organised binary PCD with float32 x y z: (height, width, 3)."""
    data = Path(path).read_bytes()
    head, width, height = {}, 0, 0
    pos = 0
    while True:
        end = data.index(b"\n", pos)
        line = data[pos:end].decode()
        pos = end + 1
        key, _, value = line.partition(" ")
        head[key] = value
        if key == "DATA":
            break
    assert head["FIELDS"] == "x y z" and head["DATA"] == "binary", head
    width, height = int(head["WIDTH"]), int(head["HEIGHT"])
    pts = np.frombuffer(data[pos : pos + width * height * 12], dtype="<f4").reshape(height, width, 3)
    return pts


def cloud_msg(pts):
    h, w, _ = pts.shape
    rec = np.zeros((h, w), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4")])
    rec["x"], rec["y"], rec["z"] = pts[..., 0], pts[..., 1], pts[..., 2]
    # A grey texture: 0x808080 as the float realsense2_camera packs rgb into.
    rec["rgb"] = np.frombuffer(np.array([0x00808080], dtype="<u4").tobytes(), dtype="<f4")[0]
    pf = T["sensor_msgs/msg/PointField"]
    fields = [pf(name=n, offset=4 * i, datatype=pf.FLOAT32, count=1) for i, n in enumerate(["x", "y", "z", "rgb"])]
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(1734480000, 250000000, "camera_depth_optical_frame"),
        height=h,
        width=w,
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=16 * w,
        data=np.frombuffer(rec.tobytes(), dtype=np.uint8),
        is_dense=False,
    )


def v3(x, y, z):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def messages(pcd):
    p = T["geometry_msgs/msg/Point"](x=0.45, y=-0.35, z=-0.2)
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    names = [f"{leg}_{j}_joint" for leg in LEGS for j in JOINTS]
    k = np.arange(30, dtype=np.float64)
    js = T["sensor_msgs/msg/JointState"](
        header=header(1734480000, 10000000, ""),
        name=names,
        position=0.01 * k - 0.15,
        velocity=0.001 * k,
        effort=37.5 * k - 500.0,
    )
    depth = np.arange(8 * 6, dtype="<u2").reshape(6, 8) * 25 + 300
    img = T["sensor_msgs/msg/Image"](
        header=header(1734480000, 250000000, "camera_depth_optical_frame"),
        height=6,
        width=8,
        encoding="16UC1",
        is_bigendian=0,
        step=16,
        data=np.frombuffer(depth.tobytes(), dtype=np.uint8),
    )
    info = T["sensor_msgs/msg/CameraInfo"](
        header=header(1734480000, 250000000, "camera_depth_optical_frame"),
        height=480,
        width=640,
        distortion_model="plumb_bob",
        d=np.zeros(5, dtype=np.float64),
        k=np.array([337.2096, 0.0, 320.0, 0.0, 432.9715, 240.0, 0.0, 0.0, 1.0]),
        r=np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        p=np.array([337.2096, 0.0, 320.0, 0.0, 0.0, 432.9715, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
        binning_x=0,
        binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
    pts = read_pcd_xyz(pcd)[::8, ::8]
    return {
        "pose": ("geometry_msgs/msg/Pose", T["geometry_msgs/msg/Pose"](position=p, orientation=q)),
        "int8": ("std_msgs/msg/Int8", T["std_msgs/msg/Int8"](data=-2)),
        "joint_state": ("sensor_msgs/msg/JointState", js),
        "point_cloud2": ("sensor_msgs/msg/PointCloud2", cloud_msg(np.ascontiguousarray(pts))),
        "image": ("sensor_msgs/msg/Image", img),
        "camera_info": ("sensor_msgs/msg/CameraInfo", info),
        # OpenSHC's /shc/pose: the body's offset from its neutral pose (linear, m) and its roll,
        # pitch, yaw (angular, rad) in a Twist.
        "twist": ("geometry_msgs/msg/Twist", T["geometry_msgs/msg/Twist"](linear=v3(0.02, -0.01, 0.005), angular=v3(0.01, -0.03, 0.05))),
    }


def main():
    pcd, out = sys.argv[1], Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    for name, (typename, msg) in messages(pcd).items():
        (out / f"{name}.cdr").write_bytes(bytes(TS.serialize_cdr(msg, typename)))
    hashes = {t: TS.hash_rihs01(t) for t in TYPES}
    (out / "hashes.json").write_text(json.dumps(hashes, indent=2) + "\n")


if __name__ == "__main__":
    main()
