"""ROS 2 message definitions (``ros2msg`` text, dependencies appended) that rwmu writes into MCAP.

The field lists follow the public ROS 2 interface definitions; a recorder embeds exactly this
kind of text in every MCAP schema record, which is what lets rwmu decode logs without a ROS install.
"""

_SEP = "=" * 80

_DEFS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/Twist": "Vector3 linear\nVector3 angular",
    "geometry_msgs/PoseWithCovariance": "Pose pose\nfloat64[36] covariance",
    "geometry_msgs/TwistWithCovariance": "Twist twist\nfloat64[36] covariance",
    "geometry_msgs/TwistStamped": "std_msgs/Header header\nTwist twist",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose",
    "sensor_msgs/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                               "float64[] effort"),
    "sensor_msgs/Imu": ("std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
                        "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
                        "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
                        "float64[9] linear_acceleration_covariance"),
    "nav_msgs/Odometry": ("std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
                          "geometry_msgs/TwistWithCovariance twist"),
    "std_msgs/MultiArrayDimension": "string label\nuint32 size\nuint32 stride",
    "std_msgs/MultiArrayLayout": "MultiArrayDimension[] dim\nuint32 data_offset",
    "std_msgs/Float64MultiArray": "MultiArrayLayout layout\nfloat64[] data",
    "std_msgs/String": "string data",
    # Our custom contact message (DESIGN.md): the schema travels in the file like any other.
    "rwmu_msgs/ContactState": "std_msgs/Header header\nstring[] name\nbool[] in_contact\nfloat64[] normal_force",
}

_DEPS = {
    "std_msgs/Header": ["builtin_interfaces/Time"],
    "geometry_msgs/Pose": ["geometry_msgs/Point", "geometry_msgs/Quaternion"],
    "geometry_msgs/Twist": ["geometry_msgs/Vector3"],
    "geometry_msgs/PoseWithCovariance": ["geometry_msgs/Pose"],
    "geometry_msgs/TwistWithCovariance": ["geometry_msgs/Twist"],
    "geometry_msgs/TwistStamped": ["std_msgs/Header", "geometry_msgs/Twist"],
    "geometry_msgs/PoseStamped": ["std_msgs/Header", "geometry_msgs/Pose"],
    "sensor_msgs/JointState": ["std_msgs/Header"],
    "sensor_msgs/Imu": ["std_msgs/Header", "geometry_msgs/Quaternion", "geometry_msgs/Vector3"],
    "nav_msgs/Odometry": ["std_msgs/Header", "geometry_msgs/PoseWithCovariance", "geometry_msgs/TwistWithCovariance"],
    "std_msgs/MultiArrayLayout": ["std_msgs/MultiArrayDimension"],
    "std_msgs/Float64MultiArray": ["std_msgs/MultiArrayLayout"],
    "rwmu_msgs/ContactState": ["std_msgs/Header"],
}


def _closure(name: str) -> list[str]:
    out: list[str] = []

    def visit(n: str) -> None:
        for d in _DEPS.get(n, []):
            if d not in out:
                out.append(d)
                visit(d)

    visit(name)
    return out


def msgdef(datatype: str) -> str:
    """The schema text of ``pkg/msg/Type`` (or ``pkg/Type``) with its dependencies appended."""
    short = datatype.replace("/msg/", "/")
    if short not in _DEFS:
        raise KeyError(f"no message definition for {datatype!r}; known: {sorted(_DEFS)}")
    parts = [_DEFS[short]]
    for dep in _closure(short):
        parts.append(f"{_SEP}\nMSG: {dep}\n{_DEFS[dep]}")
    return "\n".join(parts) + "\n"


def full_name(short: str) -> str:
    """``sensor_msgs/JointState`` -> ``sensor_msgs/msg/JointState`` (the name rosbag2 records)."""
    pkg, typ = short.split("/")
    return f"{pkg}/msg/{typ}"
