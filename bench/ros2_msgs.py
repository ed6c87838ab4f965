"""ROS 2 message codec benchmark: ``python -m bench.ros2_msgs``.

µs per ``encode`` / ``decode`` of covcon.server.ros2._msgs for the pose and setpoint messages
of the profiles (realistic values: frame ids set, floats non-zero), best of 5 runs of N calls;
with rosbags' typestore (built from the same .msg text) alongside where it is installed.
The budget: 100 vehicles x 50 Hz poses = 5000 decodes/s in one process.
"""

from __future__ import annotations

import math
import platform
import timeit
from typing import Any

from covcon.server.ros2 import _msgs as m

N = 20000
STAMP = {"sec": 1766536000, "nanosec": 123456789}
SAMPLES: dict[str, dict[str, Any]] = {
    "geometry_msgs/msg/PoseStamped": {
        "header": {"stamp": STAMP, "frame_id": "map"},
        "pose": {"position": {"x": 1.25, "y": -3.5, "z": 0.75},
                 "orientation": {"x": 0.0, "y": 0.0, "z": 0.3826834, "w": 0.9238795}},
    },
    "nav_msgs/msg/Odometry": {
        "header": {"stamp": STAMP, "frame_id": "odom"},
        "child_frame_id": "robot_7/base_link",
        "pose": {"pose": {"position": {"x": 1.25, "y": -3.5, "z": 0.0},
                          "orientation": {"z": 0.3826834, "w": 0.9238795}},
                 "covariance": [0.01 * i for i in range(36)]},
        "twist": {"twist": {"linear": {"x": 0.5}, "angular": {"z": 0.1}},
                  "covariance": [0.001 * i for i in range(36)]},
    },
    "px4_msgs/msg/VehicleLocalPosition": {
        **{f.name: 0.5 for f in m.msg_type("px4_msgs/msg/VehicleLocalPosition").fields
           if f.type.base in ("float32", "float64") and not f.type.array},
        "timestamp": 123456789, "timestamp_sample": 123456000, "xy_valid": True,
        "z_valid": True, "delta_xy": [0.0, 0.0], "delta_vxy": [math.nan, 0.0],
        "ref_lat": 47.397742, "ref_lon": 8.545594,
    },
    "px4_msgs/msg/TrajectorySetpoint": {
        "timestamp": 123456789, "position": [1.0, 2.0, -3.0],
        "velocity": [math.nan] * 3, "acceleration": [math.nan] * 3, "jerk": [math.nan] * 3,
        "yaw": 0.5, "yawspeed": math.nan,
    },
}


def us(fn: Any) -> float:
    return min(timeit.repeat(fn, number=N, repeat=5)) / N * 1e6


def main() -> None:
    print(f"{platform.processor() or platform.machine()}, {platform.python_implementation()} "
          f"{platform.python_version()}, N={N}")
    store = None
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        add: dict[str, Any] = {}
        for name in m.known_types():
            pkg, _, short = name.split("/")
            add.update(get_types_from_msg((m.MSG_DIR / pkg / f"{short}.msg").read_text(),
                                          name))
        store.register({k: v for k, v in add.items() if k not in store.fielddefs})
    except ImportError:
        pass
    for name, value in SAMPLES.items():
        data = m.encode(name, value)
        assert m.decode(name, data) is not None
        enc = us(lambda n=name, v=value: m.encode(n, v))
        dec = us(lambda n=name, d=data: m.decode(n, d))
        line = f"{name:36s} {len(data):4d} B  encode {enc:5.1f} µs  decode {dec:5.1f} µs"
        if store is not None:
            rb = us(lambda n=name, d=data, s=store: s.deserialize_cdr(d, n))
            line += f"   (rosbags decode {rb:5.1f} µs)"
        print(line)


if __name__ == "__main__":
    main()
