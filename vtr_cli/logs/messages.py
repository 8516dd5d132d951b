"""ROS 2 message definitions (ros2msg text, dependencies appended) for the topics vtr writes.

Each text is generated from rosbags' ROS 2 Humble typestore (``generate_msgdef``), as rosbag2
and ``ros2 bag`` record them, so tools that decode by schema (mcap-ros2-support, Foxglove,
rosbags) read vtr's logs; no definition is written out here.
"""

from __future__ import annotations

from rosbags.typesys import Stores, get_typestore

# the ROS 2 Humble types: what vtr writes, and how it reads bags that carry no definitions
ROS2_TYPES = get_typestore(Stores.ROS2_HUMBLE)

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
IMU = "sensor_msgs/msg/Imu"
# the types whose fields vtr reads: a log's topic of one of them must have their standard fields
READ_TYPES = (IMAGE, COMPRESSED_IMAGE, CAMERA_INFO, POSE_STAMPED, ODOMETRY, TWIST, TF_MESSAGE,
              IMU)


def msgdefs(*type_names: str) -> dict[str, str]:
    """Each type's ros2msg definition with its dependencies appended, by type name
    (``pkg/msg/Name``), from ROS2_TYPES; a type Humble does not know is a KeyError."""
    return {name: ROS2_TYPES.generate_msgdef(name, ros_version=2)[0] for name in type_names}


MSGDEFS: dict[str, str] = msgdefs(IMAGE, COMPRESSED_IMAGE, CAMERA_INFO, POSE_STAMPED, ODOMETRY,
                                  TWIST, TF_MESSAGE)


def header(stamp_ns: int, frame_id: str) -> dict:
    """A std_msgs/Header as a dict for the writer."""
    return {"stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000},
            "frame_id": frame_id}


def stamp_ns(msg_header) -> int:
    """Nanoseconds of a decoded std_msgs/Header's stamp."""
    return int(msg_header.stamp.sec) * 1_000_000_000 + int(msg_header.stamp.nanosec)
