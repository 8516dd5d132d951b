"""ROS 2 message definitions (ros2msg text, dependencies appended) for the topics vtr writes.

The texts follow the ROS 2 Humble interface files with their dependencies appended the way
rosbag2 and ``ros2 bag`` record them, so tools that decode by schema (mcap-ros2-support,
Foxglove, rosbags) read vtr's logs.
"""

from __future__ import annotations

_SEP = "=" * 80 + "\n"


def _join(main: str, *deps: tuple[str, str]) -> str:
    return main + "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)


_TIME = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n")
_HEADER = ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n")
_POINT = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n")
_VECTOR3 = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n")
_QUAT = ("geometry_msgs/Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n")
_POSE = ("geometry_msgs/Pose",
         "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n")
_TWIST = ("geometry_msgs/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n")
_TRANSFORM = ("geometry_msgs/Transform",
              "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n")
_ROI = ("sensor_msgs/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n")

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

MSGDEFS: dict[str, str] = {
    IMAGE: _join(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n", _HEADER, _TIME),
    COMPRESSED_IMAGE: _join("std_msgs/Header header\nstring format\nuint8[] data\n",
                            _HEADER, _TIME),
    CAMERA_INFO: _join(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n", _HEADER, _TIME, _ROI),
    POSE_STAMPED: _join("std_msgs/Header header\ngeometry_msgs/Pose pose\n",
                        _HEADER, _TIME, _POSE, _POINT, _QUAT),
    ODOMETRY: _join(
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        _HEADER, _TIME,
        ("geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose pose\nfloat64[36] covariance\n"),
        _POSE, _POINT, _QUAT,
        ("geometry_msgs/TwistWithCovariance",
         "geometry_msgs/Twist twist\nfloat64[36] covariance\n"),
        _TWIST, _VECTOR3),
    TWIST: _join("geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n", _VECTOR3),
    TF_MESSAGE: _join(
        "geometry_msgs/TransformStamped[] transforms\n",
        ("geometry_msgs/TransformStamped",
         "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"),
        _HEADER, _TIME, _TRANSFORM, _VECTOR3, _QUAT),
}


def header(stamp_ns: int, frame_id: str) -> dict:
    """A std_msgs/Header as a dict for the writer."""
    return {"stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000},
            "frame_id": frame_id}


def stamp_ns(msg_header) -> int:
    """Nanoseconds of a decoded std_msgs/Header's stamp."""
    return int(msg_header.stamp.sec) * 1_000_000_000 + int(msg_header.stamp.nanosec)
