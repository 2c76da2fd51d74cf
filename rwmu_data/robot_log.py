"""Writing robot logs: ROS 2 topics into MCAP, the way a recorder on a robot does.

The simulated robots, the demo and the tests all log through :class:`RobotLogWriter`, so every
dataset, simulated or "real", takes the one ingest path.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Self

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from rwmu_data.cdr import Layout, Var, encode
from rwmu_data.ros_msgs import full_name, msgdef

LIBRARY = f"{LIBRARY_IDENTIFIER} rwmu-robot-log"
"""The MCAP header's library field of the logs rwmu writes: the mcap writer's, then ours (the CDR encoder)."""


def _sec_nsec(t_ns: int) -> tuple[int, int]:
    return int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000)


def stamp(t_ns: int) -> dict:
    """A ``builtin_interfaces/Time`` from integer nanoseconds."""
    sec, nanosec = _sec_nsec(t_ns)
    return {"sec": sec, "nanosec": nanosec}


_STAMPED = {"stamp": {"sec": Var(), "nanosec": Var()}}


@cache
def _layout(kind: str, *fixed) -> Layout:
    """The compiled layout of a high-rate message kind with its constant fields ``fixed`` (names, frame ids)."""
    xyz, xyzw = {"x": Var(), "y": Var(), "z": Var()}, {"x": Var(), "y": Var(), "z": Var(), "w": Var()}
    if kind == "joint_state":
        frame_id, names = fixed
        n = Var(len(names))
        return Layout("sensor_msgs/JointState", {"header": {**_STAMPED, "frame_id": frame_id}, "name": list(names),
                                                 "position": n, "velocity": n, "effort": n})
    if kind == "imu":
        zeros = [0.0] * 9
        return Layout("sensor_msgs/Imu", {"header": {**_STAMPED, "frame_id": fixed[0]}, "orientation": xyzw,
                                          "orientation_covariance": zeros, "angular_velocity": xyz,
                                          "angular_velocity_covariance": zeros, "linear_acceleration": xyz,
                                          "linear_acceleration_covariance": zeros})
    if kind == "odometry":
        frame_id, child = fixed
        return Layout("nav_msgs/Odometry", {"header": {**_STAMPED, "frame_id": frame_id}, "child_frame_id": child,
                                            "pose": {"pose": {"position": xyz, "orientation": xyzw},
                                                     "covariance": [0.0] * 36},
                                            "twist": {"twist": {"linear": xyz, "angular": xyz},
                                                      "covariance": [0.0] * 36}})
    if kind == "contacts":
        names = fixed[0]
        return Layout("rwmu_msgs/ContactState", {"header": {**_STAMPED, "frame_id": ""}, "name": list(names),
                                                 "in_contact": Var(len(names)), "normal_force": Var(len(names))})
    if kind == "twist":
        return Layout("geometry_msgs/TwistStamped", {"header": {**_STAMPED, "frame_id": "base"},
                                                     "twist": {"linear": xyz, "angular": xyz}})
    if kind == "array":
        return Layout("std_msgs/Float64MultiArray", {"layout": {"dim": [], "data_offset": 0}, "data": Var(fixed[0])})
    raise ValueError(f"no layout for {kind!r}")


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

    def _write_bytes(self, topic: str, datatype: str, data: bytes, log_ns: int) -> None:
        channel = self._channel(topic, datatype)
        self._writer.add_message(channel, log_time=int(log_ns), data=data, publish_time=int(log_ns))
        self.count += 1

    # The high-rate kinds below pack into a compiled layout (:class:`~rwmu_data.cdr.Layout`): the same bytes as
    # :meth:`write` would give, at a tenth of the cost.
    def joint_state(self, topic: str, stamp_ns: int, log_ns: int, names: Sequence[str], position, velocity,
                    effort, frame_id: str = "") -> None:
        if not len(position) == len(velocity) == len(effort) == len(names):  # off the layout: the general encoder
            self.write(topic, "sensor_msgs/JointState", {
                "header": {"stamp": stamp(stamp_ns), "frame_id": frame_id}, "name": list(names),
                "position": position, "velocity": velocity, "effort": effort}, log_ns)
            return
        data = _layout("joint_state", frame_id, tuple(names)).pack(*_sec_nsec(stamp_ns), position, velocity, effort)
        self._write_bytes(topic, "sensor_msgs/JointState", data, log_ns)

    def imu(self, topic: str, stamp_ns: int, log_ns: int, orientation_xyzw, angular_velocity_b,
            linear_acceleration_b, frame_id: str = "base") -> None:
        data = _layout("imu", frame_id).pack(*_sec_nsec(stamp_ns), *orientation_xyzw[:4], *angular_velocity_b[:3],
                                             *linear_acceleration_b[:3])
        self._write_bytes(topic, "sensor_msgs/Imu", data, log_ns)

    def odometry(self, topic: str, stamp_ns: int, log_ns: int, position_w, orientation_xyzw, linear_velocity_b,
                 angular_velocity_b, frame_id: str = "odom", child_frame_id: str = "base") -> None:
        """Odometry with the twist in the child (body) frame, as ROS defines it."""
        data = _layout("odometry", frame_id, child_frame_id).pack(
            *_sec_nsec(stamp_ns), *position_w[:3], *orientation_xyzw[:4], *linear_velocity_b[:3],
            *angular_velocity_b[:3])
        self._write_bytes(topic, "nav_msgs/Odometry", data, log_ns)

    def contacts(self, topic: str, stamp_ns: int, log_ns: int, names: Sequence[str], in_contact,
                 normal_force=None) -> None:
        force = normal_force if normal_force is not None else (0.0,) * len(names)
        data = _layout("contacts", tuple(names)).pack(*_sec_nsec(stamp_ns), in_contact, force)
        self._write_bytes(topic, "rwmu_msgs/ContactState", data, log_ns)

    def twist(self, topic: str, stamp_ns: int, log_ns: int, linear, angular) -> None:
        data = _layout("twist").pack(*_sec_nsec(stamp_ns), *linear[:3], *angular[:3])
        self._write_bytes(topic, "geometry_msgs/TwistStamped", data, log_ns)

    def pose(self, topic: str, stamp_ns: int, log_ns: int, position, orientation_xyzw, frame_id: str = "world"):
        self.write(topic, "geometry_msgs/PoseStamped", {
            "header": {"stamp": stamp(stamp_ns), "frame_id": frame_id},
            "pose": {"position": _vec(position), "orientation": _quat(orientation_xyzw)}}, log_ns)

    def array(self, topic: str, log_ns: int, data) -> None:
        values = np.asarray(data, dtype=np.float64).reshape(-1)
        self._write_bytes(topic, "std_msgs/Float64MultiArray", _layout("array", values.size).pack(values), log_ns)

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
