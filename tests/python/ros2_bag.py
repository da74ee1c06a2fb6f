"""Writes a ROS 2 bag (rosbag2, MCAP storage) with rosbags, a writer no one here wrote: the
synthetic D435 frame of a shared PCD as ordered PointCloud2 messages (x y z rgb float32, as
realsense2_camera publishes them) on /camera/camera/depth/color/points, and a JointState topic
beside it.

    python3 tests/python/ros2_bag.py SHARED_CLOUD.pcd OUT_BAG_DIR [FRAMES]
"""

import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

sys.path.insert(0, str(Path(__file__).parent))
from ros2_golden import TS, T, cloud_msg, header, read_pcd_xyz  # noqa: E402


def main():
    pcd, out = sys.argv[1], Path(sys.argv[2])
    frames = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    pts = np.ascontiguousarray(read_pcd_xyz(pcd))
    msg = cloud_msg(pts)
    cloud_type = "sensor_msgs/msg/PointCloud2"
    joints_type = "sensor_msgs/msg/JointState"
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cam = w.add_connection("/camera/camera/depth/color/points", cloud_type, typestore=TS)
        js = w.add_connection("/joint_states", joints_type, typestore=TS)
        t0 = 1734480000 * 10**9
        for k in range(frames):
            w.write(cam, t0 + k * 100_000_000, bytes(TS.serialize_cdr(msg, cloud_type)))
            j = T[joints_type](header=header(1734480000, 0, ""), name=["AR_coxa_joint"], position=np.zeros(1),
                               velocity=np.zeros(1), effort=np.zeros(1))
            w.write(js, t0 + k * 100_000_000 + 1, bytes(TS.serialize_cdr(j, joints_type)))


if __name__ == "__main__":
    main()
