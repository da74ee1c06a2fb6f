"""A ROS 2 peer on rmw_zenoh's wire written with libraries no one here wrote: the official
Python `eclipse-zenoh` for the transport and `rosbags` for the ROS 2 messages (CDR) and their
RIHS01 type hashes. It stands in for OpenSHC's driver and the camera:

- publishes /joint_states (30 joints) at 100 Hz and an ordered PointCloud2 (x y z float32,
  12 bytes a point: another layout than realsense2_camera's) at 5 Hz, each with rmw_zenoh's
  33-byte attachment; the joints are `--stance`, and AL's become `--lifted` once a change of
  /syropod_remote/primary_leg_state arrives with AL (5) selected, as OpenSHC lifts a leg it
  turns MANUAL;
- decodes every /syropod_manipulation/primary_tip_pose legi sends, with its attachment;
- lists the ROS graph's liveliness tokens (@ros2_lv/0/**).

Prints a JSON summary when it has received `--poses` tip poses or after `--seconds`.

    python3 tests/python/ros2_peer.py --connect tcp/127.0.0.1:7447 --stance '[...30]' --lifted '[...5]'
"""

import argparse
import json
import struct
import sys
import threading
import time

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
LEGS = ["AR", "BR", "CR", "CL", "BL", "AL"]
JOINTS = ["coxa", "coxat", "femur", "tibia", "tarsus"]


def key(topic, typename):
    """rmw_zenoh's data key, built here from its design document."""
    pkg, kind, name = typename.split("/")
    return f"0/{topic.strip('/')}/{pkg}::{kind}::dds_::{name}_/{TS.hash_rihs01(typename)}"


class Publisher:
    def __init__(self, session, topic, typename):
        self.typename = typename
        self.pub = session.declare_publisher(key(topic, typename))
        self.seq = 0
        self.gid = bytes(range(16))

    def put(self, msg):
        self.seq += 1
        att = struct.pack("<qqB16s", self.seq, time.time_ns(), 16, self.gid)
        self.pub.put(bytes(TS.serialize_cdr(msg, self.typename)), attachment=att)


def header():
    now = time.time()
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=int(now), nanosec=int((now % 1) * 1e9)), frame_id=""
    )


def cloud():
    """A 32x24 ordered cloud: a wall 1.5 m ahead of the camera, every 10th point missing (NaN)."""
    h, w = 24, 32
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    pts = np.zeros((h, w, 3), dtype="<f4")
    pts[..., 0] = (u - w / 2) * 0.01
    pts[..., 1] = (v - h / 2) * 0.01
    pts[..., 2] = 1.5
    pts.reshape(-1, 3)[::10] = np.nan
    pf = T["sensor_msgs/msg/PointField"]
    fields = [pf(name=n, offset=4 * i, datatype=pf.FLOAT32, count=1) for i, n in enumerate("xyz")]
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(),
        height=h,
        width=w,
        fields=fields,
        is_bigendian=False,
        point_step=12,
        row_step=12 * w,
        data=np.frombuffer(pts.tobytes(), dtype=np.uint8),
        is_dense=False,
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--stance", required=True, help="30 joint angles, legs AR..AL, joints coxa..tarsus")
    ap.add_argument("--lifted", required=True, help="AL's 5 joint angles once it is MANUAL")
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    stance = json.loads(args.stance)
    lifted = json.loads(args.lifted)

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    session = zenoh.open(conf)

    lock = threading.Lock()
    state = {"selection": -1, "leg_state": None, "toggled": False}
    poses, attachments = [], []

    def on_int8(name):
        def cb(sample):
            v = TS.deserialize_cdr(sample.payload.to_bytes(), "std_msgs/msg/Int8").data
            with lock:
                if name == "selection":
                    state["selection"] = v
                elif state["leg_state"] is None:
                    state["leg_state"] = v
                elif v != state["leg_state"]:
                    state["leg_state"] = v
                    if state["selection"] == 5:
                        state["toggled"] = not state["toggled"]

        return cb

    def on_pose(sample):
        p = TS.deserialize_cdr(sample.payload.to_bytes(), "geometry_msgs/msg/Pose").position
        att = sample.attachment.to_bytes() if sample.attachment is not None else b""
        with lock:
            poses.append([p.x, p.y, p.z])
            attachments.append(att)

    subs = [
        session.declare_subscriber(key("/syropod_remote/primary_leg_selection", "std_msgs/msg/Int8"), on_int8("selection")),
        session.declare_subscriber(key("/syropod_remote/primary_leg_state", "std_msgs/msg/Int8"), on_int8("leg_state")),
        session.declare_subscriber(key("/syropod_manipulation/primary_tip_pose", "geometry_msgs/msg/Pose"), on_pose),
    ]
    joints_pub = Publisher(session, "/joint_states", "sensor_msgs/msg/JointState")
    cloud_pub = Publisher(session, "/camera/camera/depth/color/points", "sensor_msgs/msg/PointCloud2")
    names = [f"{leg}_{j}_joint" for leg in LEGS for j in JOINTS]
    start = time.time()
    tick = 0
    while time.time() - start < args.seconds:
        with lock:
            q = list(stance)
            if state["toggled"]:
                q[25:30] = lifted
            done = len(poses) >= args.poses
        if done:
            break
        joints_pub.put(
            T["sensor_msgs/msg/JointState"](
                header=header(),
                name=names,
                position=np.array(q, dtype=np.float64),
                velocity=np.zeros(30),
                effort=np.zeros(30),
            )
        )
        if tick % 20 == 0:
            cloud_pub.put(cloud())
        tick += 1
        time.sleep(max(0.0, start + tick * 0.01 - time.time()))
    # legi is up and streaming by now: its node and topics are in the graph.
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**") if r.ok is not None]
    with lock:
        seqs = [struct.unpack("<q", a[:8])[0] for a in attachments if len(a) == 33]
        summary = {
            "poses": len(poses),
            "last_pose": poses[-1] if poses else None,
            "attachments_ok": all(len(a) == 33 and a[16] == 16 for a in attachments) and len(attachments) > 0,
            "seq_increasing": all(b > a for a, b in zip(seqs, seqs[1:])),
            "toggled": state["toggled"],
            "tokens": tokens,
        }
    for s in subs:
        s.undeclare()
    session.close()
    print(json.dumps(summary))
    return 0 if poses else 1


if __name__ == "__main__":
    sys.exit(main())
