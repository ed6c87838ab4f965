"""ROS 2 vehicles over Zenoh, without ROS (docs/ros2.md).

- ``_msgs``: the message definitions the profiles use (as data, with the versions they
  match), CDR encoding / decoding and RIHS01 type hashes computed from them.
- ``_rmw_zenoh`` / ``_ros2dds``: the two dialects: keys, rmw_zenoh's attachment and
  liveliness (graph) tokens; zenoh-bridge-ros2dds's keys.
- ``_frames`` / ``_profiles``: the field <-> map transform, and each kind of vehicle's pose
  in / setpoint out, hold and rate.

Nothing here imports ROS: the console's own Zenoh session speaks ROS 2.
"""
