"""Writing robot logs: ROS 2 topics into MCAP, the way a recorder on a robot does.

The simulated robots, the demo and the tests all log through :class:`RobotLogWriter`, so every
dataset, simulated or "real", takes the one ingest path.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Self

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from rwmu_data.cdr import encode
from rwmu_data.ros_msgs import full_name, msgdef

LIBRARY = f"{LIBRARY_IDENTIFIER} rwmu-robot-log"
"""The MCAP header's library field of the logs rwmu writes: the mcap writer's, then ours (the CDR encoder)."""


def stamp(t_ns: int) -> dict:
    """A ``builtin_interfaces/Time`` from integer nanoseconds."""
    return {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)}


def _vec(v: Sequence[float]) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(q_xyzw: Sequence[float]) -> dict:
    return {"x": float(q_xyzw[0]), "y": float(q_xyzw[1]), "z": float(q_xyzw[2]), "w": float(q_xyzw[3])}


class RobotLogWriter:
    """Writes ROS 2 messages into one MCAP file (the ``ros2`` profile: ``ros2msg`` schemas, CDR messages).

    Every method takes ``stamp_ns`` (the publisher's header stamp) and ``log_ns`` (when the
    recorder received the message); messages without a header only use ``log_ns``.

    Args:
        path: the ``.mcap`` file to write (its folder must exist).
        chunk_size: bytes per chunk; a crash loses at most the chunk being written.
    """

    def __init__(self, path: str | Path, chunk_size: int = 1024 * 1024, compression: str = "zstd"):
        self.path = Path(path)
        self._file = open(self.path, "wb")  # noqa: SIM115 - held for the writer's life, closed in close()
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.count = 0

    def _channel(self, topic: str, short: str) -> int:
        if topic not in self._channels:
            if short not in self._schemas:
                self._schemas[short] = self._writer.register_schema(full_name(short), SchemaEncoding.ROS2,
                                                                    msgdef(short).encode())
            self._channels[topic] = self._writer.register_channel(topic, MessageEncoding.CDR, self._schemas[short])
        return self._channels[topic]

    def metadata(self, name: str, data: dict[str, object]) -> None:
        """A named key-value record (MCAP Metadata) saying how the log was made; ingest keeps it in the file's
        report, so the dataset's lineage carries it. Values are written as strings."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def write(self, topic: str, datatype: str, msg: dict, log_ns: int) -> None:
        """Write any message type of :mod:`rwmu_data.ros_msgs` given as a dict (one type per topic)."""
        channel = self._channel(topic, datatype.replace("/msg/", "/"))
        self._writer.add_message(channel, log_time=int(log_ns), data=encode(datatype, msg), publish_time=int(log_ns))
        self.count += 1

    def joint_state(self, topic: str, stamp_ns: int, log_ns: int, names: Sequence[str], position, velocity,
                    effort, frame_id: str = "") -> None:
        self.write(topic, "sensor_msgs/JointState", {
            "header": {"stamp": stamp(stamp_ns), "frame_id": frame_id}, "name": list(names),
            "position": position, "velocity": velocity, "effort": effort}, log_ns)

    def imu(self, topic: str, stamp_ns: int, log_ns: int, orientation_xyzw, angular_velocity_b,
            linear_acceleration_b, frame_id: str = "base") -> None:
        self.write(topic, "sensor_msgs/Imu", {
            "header": {"stamp": stamp(stamp_ns), "frame_id": frame_id}, "orientation": _quat(orientation_xyzw),
            "orientation_covariance": [0.0] * 9, "angular_velocity": _vec(angular_velocity_b),
            "angular_velocity_covariance": [0.0] * 9, "linear_acceleration": _vec(linear_acceleration_b),
            "linear_acceleration_covariance": [0.0] * 9}, log_ns)

    def odometry(self, topic: str, stamp_ns: int, log_ns: int, position_w, orientation_xyzw, linear_velocity_b,
                 angular_velocity_b, frame_id: str = "odom", child_frame_id: str = "base") -> None:
        """Odometry with the twist in the child (body) frame, as ROS defines it."""
        self.write(topic, "nav_msgs/Odometry", {
            "header": {"stamp": stamp(stamp_ns), "frame_id": frame_id}, "child_frame_id": child_frame_id,
            "pose": {"pose": {"position": _vec(position_w), "orientation": _quat(orientation_xyzw)},
                     "covariance": [0.0] * 36},
            "twist": {"twist": {"linear": _vec(linear_velocity_b), "angular": _vec(angular_velocity_b)},
                      "covariance": [0.0] * 36}}, log_ns)

    def contacts(self, topic: str, stamp_ns: int, log_ns: int, names: Sequence[str], in_contact,
                 normal_force=None) -> None:
        force = normal_force if normal_force is not None else [0.0] * len(names)
        self.write(topic, "rwmu_msgs/ContactState", {
            "header": {"stamp": stamp(stamp_ns), "frame_id": ""}, "name": list(names),
            "in_contact": [bool(c) for c in in_contact], "normal_force": force}, log_ns)

    def twist(self, topic: str, stamp_ns: int, log_ns: int, linear, angular) -> None:
        self.write(topic, "geometry_msgs/TwistStamped", {
            "header": {"stamp": stamp(stamp_ns), "frame_id": "base"},
            "twist": {"linear": _vec(linear), "angular": _vec(angular)}}, log_ns)

    def pose(self, topic: str, stamp_ns: int, log_ns: int, position, orientation_xyzw, frame_id: str = "world"):
        self.write(topic, "geometry_msgs/PoseStamped", {
            "header": {"stamp": stamp(stamp_ns), "frame_id": frame_id},
            "pose": {"position": _vec(position), "orientation": _quat(orientation_xyzw)}}, log_ns)

    def array(self, topic: str, log_ns: int, data) -> None:
        self.write(topic, "std_msgs/Float64MultiArray",
                   {"layout": {"dim": [], "data_offset": 0}, "data": data}, log_ns)

    def marker(self, log_ns: int, text: str, topic: str = "/episode") -> None:
        """An episode marker: ``start``, ``end`` (time-out) or ``failure`` (ends with a termination)."""
        self.write(topic, "std_msgs/String", {"data": text}, log_ns)

    def close(self) -> None:
        self._writer.finish()
        self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
