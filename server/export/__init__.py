"""Runs out of the console: MCAP files for Foxglove and ROS 2 (``covcon export --mcap``,
``GET /api/runs/{id}/export.mcap``) and the live Foxglove WebSocket channel (``covcon serve
--foxglove``). docs/foxglove.md.

- ``_ros2``: ``geometry_msgs/msg/PoseStamped`` CDR in batches, ``ros2msg`` schema text;
- ``_scene``: the Foxglove messages (scene, grids, transforms, logs) of a frame;
- ``_channels``: the topics, on a context of their own;
- ``_run`` / ``_writer``: a stored run epoch and its MCAP file;
- ``_bag``: the rosbag2 directory (``metadata.yaml``) and the streamed export;
- ``_live``: the live WebSocket server fed from the live runs.
"""

from ._bag import FdWriter, McapStream, export_path, is_bag_dir, write_bag
from ._channels import Channels, pose_topic
from ._live import FoxgloveLive
from ._ros2 import POSE_STAMPED, pose_stamped_batch, ros2msg_schema
from ._run import ExportError, RunEpoch, run_epoch
from ._scene import FIELD_FRAME, SceneFrame, frame_transforms, grid, log_message, scene_update
from ._writer import (
    DEFAULT_SCENE_HZ,
    MAX_SCENE_HZ,
    MIN_SCENE_HZ,
    Summary,
    export_mcap,
    map_poses,
    replay_frames,
)

__all__ = [
    "DEFAULT_SCENE_HZ", "MAX_SCENE_HZ", "MIN_SCENE_HZ", "FIELD_FRAME", "POSE_STAMPED", "Channels",
    "ExportError", "FdWriter", "FoxgloveLive", "McapStream", "RunEpoch", "SceneFrame", "Summary",
    "export_mcap", "export_path", "frame_transforms", "grid", "is_bag_dir", "log_message",
    "map_poses", "pose_stamped_batch", "pose_topic", "replay_frames", "ros2msg_schema",
    "run_epoch", "scene_update", "write_bag",
]
