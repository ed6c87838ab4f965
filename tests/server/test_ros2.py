"""The experimental ROS 2 bridge: CDR round trip, rmw_zenoh key naming, Zenoh hop."""

import json
import math
import time

import pytest
import zenoh

from covcon.server.bridge import session_config
from covcon.server.bridge.ros2 import Ros2PoseBridge, decode_pose, encode_pose, topic_key

from .conftest import free_port, wait_for


def test_pose_stamped_cdr_round_trip():
    data = encode_pose(1.5, -2.25, 0.75, 0.6, 1767225600.125, frame_id="lab")
    assert data[:4] == b"\x00\x01\x00\x00"  # CDR little-endian encapsulation header
    back = decode_pose(data)
    assert back["p"] == [1.5, -2.25, 0.75]
    assert back["yaw"] == pytest.approx(0.6, abs=1e-12)
    assert back["t"] == pytest.approx(1767225600.125, abs=1e-6)
    assert back["frame_id"] == "lab"
    assert decode_pose(encode_pose(0, 0, 0, -3.0, 0.0))["yaw"] == pytest.approx(-3.0)


def test_rmw_zenoh_key_naming():
    assert topic_key("/covcon/ugv1/pose") == \
        "0/covcon/ugv1/pose/geometry_msgs::msg::dds_::PoseStamped_/*"
    assert topic_key("/p", domain_id=7, type_hash="RIHS01_ab").startswith("7/p/")
    with pytest.raises(ValueError):
        topic_key("relative")


def test_bridge_turns_ros_poses_into_covcon_poses_and_back():
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = zenoh.open(session_config(listen=[ep]))
    b = zenoh.open(session_config(connect=[ep], mode="client"))
    try:
        bridge = Ros2PoseBridge(a, "lab", ["ugv1"])
        covcon, ros = [], []
        b.declare_subscriber("covcon/lab/agents/ugv1/pose",
                             lambda s: covcon.append(json.loads(s.payload.to_bytes())))
        b.declare_subscriber(topic_key("/covcon/ugv1/pose"),
                             lambda s: ros.append(decode_pose(s.payload.to_bytes())))
        time.sleep(0.3)
        key_in = topic_key("/covcon/ugv1/pose_in", type_hash="TypeHashNotSupported")
        b.put(key_in, encode_pose(2.0, 3.0, 0.0, math.pi / 2, time.time()))
        wait_for(lambda: covcon and ros, timeout=5)
        assert covcon[0]["p"] == [2.0, 3.0, 0.0] and covcon[0]["seq"] == 0
        assert covcon[0]["yaw"] == pytest.approx(math.pi / 2)
        assert ros[0]["p"] == [2.0, 3.0, 0.0]  # the CovCon pose, republished for ROS 2
        bridge.close()
    finally:
        b.close()
        a.close()

