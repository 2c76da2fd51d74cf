"""Per-stream extraction: decoded messages -> time-stamped rows -> the fields a profile asks for.

Each stream kind turns one decoded message into one row of *raw* floats (cheap, in Python, per
message); derived fields such as projected gravity are computed afterwards on whole arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rwmu_data.profile import Profile, Segment, Stream

Timeline = str  # "header" | "log"


class _Attr(dict):
    """Attribute access over decoded JSON, so one extractor serves CDR, protobuf and JSON."""

    def __getattr__(self, name):
        try:
            v = self[name]
        except KeyError:
            raise AttributeError(name) from None
        return _Attr(v) if isinstance(v, dict) else v


def header_stamp_ns(msg) -> int | None:
    """Header stamp in ns, or None when the message has no header or an unset (zero) stamp.

    Drivers that never fill the stamp leave it at 0; those messages fall back to log_time.
    """
    header = getattr(msg, "header", None)
    if header is None:
        return None
    st = header.stamp
    sec = getattr(st, "sec", None)
    nsec = getattr(st, "nanosec", None)
    if nsec is None:
        nsec = getattr(st, "nsec", 0)
    try:  # JSON may carry 1e400 (inf), a 400-digit integer or a string: one bad message, not an OverflowError
        t = int(sec) * 1_000_000_000 + int(nsec)
    except (OverflowError, TypeError, ValueError):
        raise RejectedMessage(f"header stamp {str(sec)[:24]} s {str(nsec)[:24]} ns is not a time") from None
    if not 0 <= t < 1 << 63:
        raise RejectedMessage("header stamp outside 0 .. 2^63 - 1 ns")
    return t if t else None


def projected_gravity(q_xyzw: np.ndarray) -> np.ndarray:
    """Gravity direction (0, 0, -1) in the body frame, for body-to-world quaternions. Shape: (n, 4) -> (n, 3)."""
    x, y, z, w = (q_xyzw[:, i] for i in range(4))
    # Third row of R(q), negated: R^T @ (0, 0, -1) = -(R[2, :]).
    return -np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)


def canonical_quat(q_xyzw: np.ndarray, reference=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """Flip quaternions into the hemisphere of ``reference`` (default: w >= 0) so each rotation has one
    representation. Shape: (n, 4) -> (n, 4)."""
    return np.where((q_xyzw @ np.asarray(reference))[:, None] < 0, -q_xyzw, q_xyzw)


class RejectedMessage(Exception):
    """A message that cannot fill its stream (a joint missing or named twice, a short array); counted, not fatal."""


QUAT_NORM_TOL = 0.01
"""How far from 1 a quaternion's norm may be. Drivers publish unit quaternions (float32 rounding is ~1e-7); an
all-zero one is ROS's "no orientation estimate", from which no gravity direction can be made."""

QUAT_COLUMNS = {"imu": 0, "odometry": 9, "pose": 3}
"""Where each stream kind's orientation quaternion (x, y, z, w) sits in its raw row."""


@dataclass
class StreamBuffer:
    """Collects one stream's rows from a file, then hands out the fields segments ask for."""

    stream: Stream
    joints: tuple[str, ...]
    array_len: int = 0
    """For array streams: how many leading elements the profile's segments need."""
    uses_orientation: bool = False
    """Whether a profile segment is made from the stream's quaternion (gravity, orientation): then it must be unit."""
    stamps: list[int] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    timeline_used: set[str] = field(default_factory=set)
    log_minus_stamp: list[int] = field(default_factory=list)
    """log_time - header stamp per message: transport delay plus any clock offset."""
    _index_cache: dict[tuple, list[int]] = field(default_factory=dict)

    def add(self, msg, log_ns: int, timeline: Timeline) -> None:
        untyped = isinstance(msg, dict)
        if untyped:
            msg = _Attr(msg)
        try:
            row = self._row(msg)
            if untyped:  # JSON may carry strings or nulls where CDR guarantees numbers: one bad message, not NaN
                row = [float(x) for x in row]
            if self.uses_orientation:
                self._check_quat(row)
            t = header_stamp_ns(msg) if timeline == "header" else None
        except RejectedMessage as e:
            self.rejected[str(e)] = self.rejected.get(str(e), 0) + 1
            return
        except (AttributeError, TypeError, IndexError, KeyError, ValueError) as e:
            key = f"malformed {self.stream.kind} message ({type(e).__name__}: {e})"
            self.rejected[key] = self.rejected.get(key, 0) + 1
            return
        if t is None:
            self.timeline_used.add("log")
            self.stamps.append(log_ns)
        else:
            self.timeline_used.add("header")
            self.stamps.append(t)
            self.log_minus_stamp.append(log_ns - t)
        self.rows.append(row)

    def _names_index(self, names, wanted: tuple[str, ...]) -> list[int]:
        key = tuple(names)
        idx = self._index_cache.get(key)
        if idx is None:
            pos = {n: i for i, n in enumerate(key)}
            missing = [w for w in wanted if w not in pos]
            if missing:
                raise RejectedMessage(f"message lacks {missing[:3]}{'...' if len(missing) > 3 else ''}")
            if len(pos) < len(key):  # the last of a repeated name would silently win
                twice = sorted({n for n in key if key.count(n) > 1} & set(wanted))
                if twice:
                    raise RejectedMessage(f"message names {twice[:3]}{'...' if len(twice) > 3 else ''} more than once")
            idx = self._index_cache[key] = [pos[w] for w in wanted]
        return idx

    def _check_quat(self, row) -> None:
        i = QUAT_COLUMNS[self.stream.kind]
        q = [float(x) for x in row[i:i + 4]]
        norm = math.sqrt(sum(x * x for x in q))
        if not math.isfinite(norm) or abs(norm - 1.0) > QUAT_NORM_TOL:
            why = "all zero (no orientation estimate)" if norm == 0 else f"of norm {norm:.3g}"
            raise RejectedMessage(f"orientation quaternion {why}, not a unit quaternion")

    def _row(self, msg) -> list[float]:
        kind = self.stream.kind
        if kind == "joint_state":
            idx = self._names_index(msg.name, self.joints)
            p, v, e = msg.position, msg.velocity, msg.effort
            if len(p) != len(msg.name) or len(v) != len(msg.name) or len(e) != len(msg.name):
                raise RejectedMessage("position/velocity/effort lengths differ from name")
            if isinstance(p, np.ndarray):  # rosbags decodes float arrays to numpy
                return np.concatenate([p[idx], v[idx], e[idx]])
            return [p[i] for i in idx] + [v[i] for i in idx] + [e[i] for i in idx]
        if kind == "imu":
            q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
            return [q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z]
        if kind == "odometry":
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            v, w = msg.twist.twist.linear, msg.twist.twist.angular
            return [v.x, v.y, v.z, w.x, w.y, w.z, p.x, p.y, p.z, q.x, q.y, q.z, q.w]
        if kind == "contact_state":
            idx = self._names_index(msg.name, self.stream.names)
            c, f = msg.in_contact, msg.normal_force
            if len(c) != len(msg.name):
                raise RejectedMessage("in_contact length differs from name")
            force = [f[i] for i in idx] if len(f) == len(msg.name) else [0.0] * len(idx)
            return [float(c[i]) for i in idx] + force
        if kind == "twist":
            tw = getattr(msg, "twist", msg)  # TwistStamped or plain Twist
            v, w = tw.linear, tw.angular
            return [v.x, v.y, v.z, w.x, w.y, w.z]
        if kind == "pose":
            pose = getattr(msg, "pose", msg)  # PoseStamped or plain Pose
            p, q = pose.position, pose.orientation
            return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
        if kind == "array":
            data = msg.data
            if len(data) < self.array_len:
                raise RejectedMessage(f"array of {len(data)} values, the profile needs {self.array_len}")
            return data[: self.array_len] if isinstance(data, np.ndarray) else list(data[: self.array_len])
        raise AssertionError(kind)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(stamps int64 (n,), raw rows float64 (n, k)) in arrival order."""
        n = len(self.rows)
        width = len(self.rows[0]) if n else 0
        return np.asarray(self.stamps, dtype=np.int64), np.asarray(self.rows, dtype=np.float64).reshape(n, width)


def field_values(stream: Stream, joints: tuple[str, ...], raw: np.ndarray, seg: Segment) -> np.ndarray:
    """Columns of one segment from a stream's raw rows. Shape: (n, k) -> (n, seg.dim)."""
    kind, name = stream.kind, seg.field
    if kind == "joint_state":
        block = {"position": 0, "velocity": 1, "effort": 2}[name] * len(joints)
        cols = [block + joints.index(i) for i in seg.items]
        return raw[:, cols]
    if kind == "imu":
        if name == "projected_gravity":
            return projected_gravity(raw[:, 0:4])
        if name == "orientation":
            return canonical_quat(raw[:, 0:4], stream.quat_reference)
        return raw[:, {"angular_velocity": slice(4, 7), "linear_acceleration": slice(7, 10)}[name]]
    if kind == "odometry":
        if name == "projected_gravity":
            return projected_gravity(raw[:, 9:13])
        if name == "orientation":
            return canonical_quat(raw[:, 9:13], stream.quat_reference)
        return raw[:, {"linear_velocity": slice(0, 3), "angular_velocity": slice(3, 6), "position": slice(6, 9)}[name]]
    if kind == "contact_state":
        n_names = len(stream.names)
        block = 0 if name == "in_contact" else n_names
        return raw[:, [block + stream.names.index(i) for i in seg.items]]
    if kind == "twist":
        if name == "planar":
            return raw[:, [0, 1, 5]]
        return raw[:, {"linear": slice(0, 3), "angular": slice(3, 6)}[name]]
    if kind == "pose":
        return raw[:, 0:3] if name == "position" else canonical_quat(raw[:, 3:7], stream.quat_reference)
    if kind == "array":
        return raw[:, seg.offset: seg.offset + seg.dim]
    raise AssertionError(kind)


def make_buffers(profile: Profile) -> dict[str, StreamBuffer]:
    """One empty buffer per profile stream."""
    out = {}
    for name, stream in profile.streams.items():
        need = max((s.offset + s.dim for f in profile.features.values() for s in f.segments if s.stream == name),
                   default=0)
        quat = any(s.stream == name and s.field in ("projected_gravity", "orientation")
                   for f in profile.features.values() for s in f.segments) and stream.kind in QUAT_COLUMNS
        out[name] = StreamBuffer(stream=stream, joints=profile.joints, array_len=need, uses_orientation=quat)
    return out
