"""Robot profiles: the one source of truth for a robot's feature layout and where it comes from in a log.

A profile is a TOML file (see ``rwmu_data/profiles/anymal_d.toml``). It names the joints, the
*streams* (one per log topic: its message kind, resampling method and maximum sample age) and the
dataset *features* (``observation.state``, ``action``, ...), each an ordered list of *segments*
that take a field of a stream. Every dimension gets a name.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

from rwmu_data.errors import ProfileError

Method = Literal["latest", "any", "next"]

# Fields each stream kind offers. ``None``: the field is named, its items chosen by name
# (joints or the stream's `names`); an int: the field has that many positional dimensions;
# ``"array"``: positional, as long as the segment asks.
STREAM_FIELDS: dict[str, dict[str, int | None | str]] = {
    "joint_state": {"position": None, "velocity": None, "effort": None},
    "imu": {"angular_velocity": 3, "linear_acceleration": 3, "orientation": 4, "projected_gravity": 3},
    "odometry": {"linear_velocity": 3, "angular_velocity": 3, "position": 3, "orientation": 4,
                 "projected_gravity": 3},
    "contact_state": {"in_contact": None, "normal_force": None},
    "twist": {"linear": 3, "angular": 3, "planar": 3},
    "pose": {"position": 3, "orientation": 4},
    "array": {"data": "array"},
}
STREAM_UNITS: dict[str, dict[str, str | tuple[str, ...]]] = {
    "joint_state": {"position": "rad", "velocity": "rad/s", "effort": "N m"},
    "imu": {"angular_velocity": "rad/s", "linear_acceleration": "m/s^2", "orientation": "quaternion",
            "projected_gravity": "g"},
    "odometry": {"linear_velocity": "m/s", "angular_velocity": "rad/s", "position": "m", "orientation": "quaternion",
                 "projected_gravity": "g"},
    "contact_state": {"in_contact": "0/1", "normal_force": "N"},
    "twist": {"linear": "m/s", "angular": "rad/s", "planar": ("m/s", "m/s", "rad/s")},
    "pose": {"position": "m", "orientation": "quaternion"},
}
"""The unit of each field's dimensions (one for all, or one per positional dimension); joint states as revolute
joints. An ``array`` field's unit is its robot's (e.g. joint targets in rad): not fixed here."""
STREAM_METHODS = ("latest", "any", "next")
# Features a profile may define. `observation.state` and `action` are required.
FEATURE_KEYS = ("observation.state", "observation.privileged", "observation.command", "action")
PROFILE_KEYS = ("name", "robot_type", "fps", "task", "joints", "streams", "features", "anchor_lead_s")


@dataclass(frozen=True, kw_only=True)
class Stream:
    """One log topic and how it is resampled onto frames."""

    name: str
    topic: str
    kind: str
    method: Method = "latest"
    max_age_s: float
    """A sample older than this at a frame time does not count for that frame."""
    names: tuple[str, ...] = ()
    """Item names for named fields of kinds other than joint_state (e.g. contact bodies)."""
    quat_reference: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """Orientations are sign-flipped into the hemisphere of this quaternion (x, y, z, w), so q and -q (one
    rotation) get one set of numbers that stays continuous near the poses the robot works in; the default
    identity means w >= 0. A tool pointing down sits at w = 0: its profile uses (1, 0, 0, 0) instead."""

    @property
    def max_age_ns(self) -> int:
        return round(self.max_age_s * 1e9)


@dataclass(frozen=True, kw_only=True)
class Segment:
    """A contiguous run of a feature's dimensions, taken from one field of one stream."""

    stream: str
    field: str
    names: tuple[str, ...]
    """Dataset dimension names."""
    items: tuple[str, ...] = ()
    """For named fields: the message item (joint, body) behind each dimension, in order."""
    offset: int = 0
    """For positional array fields: index of the first element taken."""

    @property
    def dim(self) -> int:
        return len(self.names)


@dataclass(frozen=True, kw_only=True)
class Feature:
    key: str
    segments: tuple[Segment, ...]

    @property
    def names(self) -> list[str]:
        return [n for s in self.segments for n in s.names]

    @property
    def dim(self) -> int:
        return sum(s.dim for s in self.segments)


@dataclass(frozen=True, kw_only=True)
class Profile:
    """A validated robot profile."""

    name: str
    robot_type: str
    fps: int
    task: str
    joints: tuple[str, ...]
    streams: dict[str, Stream]
    features: dict[str, Feature]
    anchor_lead_s: float = 0.002
    """With an action stream (method "next"), frames sit this long before the first action's stamp,
    so that the grid follows the robot's control loop and actions arrive just after their frame."""
    path: str = ""
    """Where the profile was read from (for error messages and lineage)."""
    raw: dict = field(default_factory=dict, repr=False)
    """The TOML as parsed; saved into lineage so a dataset carries the exact profile it used."""

    @property
    def anchor_lead_ns(self) -> int:
        return round(self.anchor_lead_s * 1e9)

    @property
    def period_ns(self) -> int:
        return 1_000_000_000 // self.fps

    def topics(self) -> dict[str, str]:
        """Topic -> stream name."""
        return {s.topic: s.name for s in self.streams.values()}

    def units(self, key: str) -> list[str | None]:
        """The unit of each dimension of feature ``key`` (:data:`STREAM_UNITS`), None where its field fixes none."""
        out: list[str | None] = []
        for seg in self.features[key].segments:
            unit = STREAM_UNITS.get(self.streams[seg.stream].kind, {}).get(seg.field)
            if isinstance(unit, tuple):
                out += list(unit[seg.offset:seg.offset + seg.dim]) if len(unit) >= seg.offset + seg.dim \
                    else [None] * seg.dim
            else:
                out += [unit] * seg.dim
        return out


def builtin_profiles() -> list[str]:
    """Names of the profiles shipped with rwmu."""
    root = resources.files("rwmu_data") / "profiles"
    return sorted(p.name.removesuffix(".toml") for p in root.iterdir() if p.name.endswith(".toml"))


def load_profile(name_or_path: str | Path, topic_overrides: dict[str, str] | None = None) -> Profile:
    """Load a shipped profile by name, or a user's TOML by path.

    Args:
        name_or_path: ``"anymal_d"`` or a path to a ``.toml`` file.
        topic_overrides: stream name -> topic, applied on top of the file's topic map.

    Raises:
        ProfileError: the profile does not exist or is malformed; the message names the field.
    """
    text, where = _read_profile_text(name_or_path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ProfileError(f"{where}: not valid TOML ({e})") from None
    for stream, topic in (topic_overrides or {}).items():
        if stream not in raw.get("streams", {}):
            raise ProfileError(f"{where}: cannot override topic of unknown stream {stream!r}; "
                               f"streams are {sorted(raw.get('streams', {}))}")
        raw["streams"][stream]["topic"] = topic
    return parse_profile(raw, where)


def _read_profile_text(name_or_path: str | Path) -> tuple[str, str]:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ProfileError(f"profile file {str(p)!r} does not exist")
        try:
            return p.read_text(), str(p)
        except UnicodeDecodeError:
            raise ProfileError(f"profile file {str(p)!r} is not text (a binary file?); a profile is a TOML file") \
                from None
    name = str(name_or_path)
    if name not in builtin_profiles():
        raise ProfileError(f"unknown profile {name!r}; shipped profiles are {builtin_profiles()}, "
                           "or pass the path of your own .toml")
    res = resources.files("rwmu_data") / "profiles" / f"{name}.toml"
    return res.read_text(), f"profile {name!r}"


def parse_profile(raw: dict, where: str = "profile") -> Profile:
    """Validate a parsed profile TOML and build the :class:`Profile`.

    Raises:
        ProfileError: a field is missing, of the wrong type or inconsistent; the message names it.
    """
    try:
        return _parse_profile(raw, where)
    except ProfileError:
        raise
    except (TypeError, ValueError, AttributeError, KeyError) as e:  # a type no check below foresaw
        raise ProfileError(f"{where}: malformed profile ({type(e).__name__}: {e}); compare it with "
                           "`rwmu-data profiles anymal_d`") from None


def _parse_profile(raw: dict, where: str) -> Profile:

    def need(table: dict, key: str, typ: type | tuple[type, ...], ctx: str):
        if key not in table:
            raise ProfileError(f"{where}: {ctx or 'the profile'} is missing the field `{key}`")
        value = table[key]
        types = typ if isinstance(typ, tuple) else (typ,)
        # bool is an int subclass: `max_age_s = true` must not pass as 1.0.
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise ProfileError(f"{where}: `{ctx}{'.' if ctx else ''}{key}` must be {_typename(typ)}, got {value!r}")
        return value

    unknown = set(raw) - set(PROFILE_KEYS)
    if unknown:
        raise ProfileError(f"{where}: unknown top-level fields {sorted(unknown)}; allowed are {list(PROFILE_KEYS)}")
    name = need(raw, "name", str, "")
    fps = need(raw, "fps", int, "")
    if fps <= 0 or 1_000_000_000 % fps:
        raise ProfileError(f"{where}: `fps` must be a positive divisor of 1e9 (exact ns grid), got {fps}")
    joints = tuple(need(raw, "joints", list, ""))
    if not joints:
        raise ProfileError(f"{where}: `joints` must list at least one joint name, got []")
    _check_names(joints, f"{where}: `joints`")

    streams: dict[str, Stream] = {}
    raw_streams = need(raw, "streams", dict, "")
    topics_seen: dict[str, str] = {}
    for sname, st in raw_streams.items():
        ctx = f"streams.{sname}"
        if not isinstance(st, dict):
            raise ProfileError(f"{where}: `{ctx}` must be a table, got {st!r}")
        kind = need(st, "kind", str, ctx)
        if kind not in STREAM_FIELDS:
            raise ProfileError(f"{where}: `{ctx}.kind` must be one of {sorted(STREAM_FIELDS)}, got {kind!r}")
        method = st.get("method", "latest")
        if method not in STREAM_METHODS:
            raise ProfileError(f"{where}: `{ctx}.method` must be one of {list(STREAM_METHODS)}, got {method!r}")
        if method == "any" and kind != "contact_state":
            raise ProfileError(f"{where}: `{ctx}.method` \"any\" only applies to contact_state streams, not {kind!r}")
        max_age = need(st, "max_age_s", (int, float), ctx)
        if max_age <= 0:
            raise ProfileError(f"{where}: `{ctx}.max_age_s` must be > 0, got {max_age}")
        topic = need(st, "topic", str, ctx)
        if topic in topics_seen:
            raise ProfileError(f"{where}: topic {topic!r} is used by both streams {topics_seen[topic]!r} and {sname!r}")
        topics_seen[topic] = sname
        if not isinstance(st.get("names", []), list):
            raise ProfileError(f"{where}: `{ctx}.names` must be a list of names, got {st['names']!r}")
        names = tuple(st.get("names", ()))
        if kind == "contact_state" and not names:
            raise ProfileError(f"{where}: `{ctx}.names` must list the contact bodies for a contact_state stream")
        _check_names(names, f"{where}: `{ctx}.names`")
        unknown = set(st) - {"topic", "kind", "method", "max_age_s", "names", "quat_reference"}
        if unknown:
            raise ProfileError(f"{where}: `{ctx}` has unknown fields {sorted(unknown)}")
        ref = st.get("quat_reference", [0.0, 0.0, 0.0, 1.0])
        if (not isinstance(ref, list) or len(ref) != 4 or not all(isinstance(x, (int, float)) for x in ref)
                or abs(sum(x * x for x in ref) - 1.0) > 1e-6):
            raise ProfileError(f"{where}: `{ctx}.quat_reference` must be a unit quaternion [x, y, z, w], got {ref!r}")
        streams[sname] = Stream(name=sname, topic=topic, kind=kind, method=method, max_age_s=float(max_age),
                                names=names, quat_reference=tuple(float(x) for x in ref))

    features: dict[str, Feature] = {}
    raw_features = need(raw, "features", dict, "")
    for key, ft in raw_features.items():
        if key not in FEATURE_KEYS:
            raise ProfileError(f"{where}: unknown feature `features.{key}`; allowed are {list(FEATURE_KEYS)}")
        if not isinstance(ft, dict) or set(ft) - {"segments"}:
            raise ProfileError(f"{where}: `features.\"{key}\"` must be a table with only `segments`, got {ft!r}")
        segs = [_parse_segment(seg, f"features.\"{key}\".segments[{i}]", streams, joints, where)
                for i, seg in enumerate(need(ft, "segments", list, f"features.\"{key}\""))]
        feature = Feature(key=key, segments=tuple(segs))
        _check_names(tuple(feature.names), f"{where}: dimension names of `{key}`")
        features[key] = feature
    for key in ("observation.state", "action"):
        if key not in features:
            raise ProfileError(f"{where}: the feature `features.\"{key}\"` is required")
    used = {s.stream for f in features.values() for s in f.segments}
    unused = set(streams) - used
    if unused:
        raise ProfileError(f"{where}: streams {sorted(unused)} feed no feature; remove them or use them in a segment")

    lead = raw.get("anchor_lead_s", 0.002)
    if not isinstance(lead, (int, float)) or not 0 <= lead < 1 / fps:
        raise ProfileError(f"{where}: `anchor_lead_s` must be in [0, 1/fps), got {lead!r}")
    return Profile(name=name, robot_type=raw.get("robot_type", name), fps=fps, anchor_lead_s=float(lead),
                   task=raw.get("task", name), joints=joints, streams=streams, features=features,
                   path=where, raw=raw)


def _parse_segment(seg: dict, ctx: str, streams: dict[str, Stream], joints: tuple[str, ...], where: str) -> Segment:
    if not isinstance(seg, dict):
        raise ProfileError(f"{where}: `{ctx}` must be a table like {{ source = \"stream.field\", ... }}, got {seg!r}")
    source = seg.get("source")
    if not isinstance(source, str) or "." not in source:
        raise ProfileError(f"{where}: `{ctx}.source` must be \"stream.field\", got {source!r}")
    sname, fname = source.split(".", 1)
    if sname not in streams:
        raise ProfileError(f"{where}: `{ctx}.source` names unknown stream {sname!r}; streams are {sorted(streams)}")
    stream = streams[sname]
    fields = STREAM_FIELDS[stream.kind]
    if fname not in fields:
        raise ProfileError(f"{where}: `{ctx}.source`: a {stream.kind} stream has fields {sorted(fields)}, "
                           f"got {fname!r}")
    size = fields[fname]
    unknown = set(seg) - {"source", "names", "prefix", "select", "offset"}
    if unknown:
        raise ProfileError(f"{where}: `{ctx}` has unknown fields {sorted(unknown)}")
    names = seg.get("names")
    prefix = seg.get("prefix")
    if (names is None) == (prefix is None):
        raise ProfileError(f"{where}: `{ctx}` needs exactly one of `names` (explicit) or `prefix` (+ item names)")
    if names is not None and not isinstance(names, list):
        raise ProfileError(f"{where}: `{ctx}.names` must be a list of dimension names, got {names!r}")
    if prefix is not None and not isinstance(prefix, str):
        raise ProfileError(f"{where}: `{ctx}.prefix` must be a string, got {prefix!r}")

    if size is None:  # named items: joints, or the stream's names
        pool = joints if stream.kind == "joint_state" else stream.names
        select = seg.get("select", list(pool))
        if select == "joints":
            select = list(joints)
        if not isinstance(select, list):
            raise ProfileError(f"{where}: `{ctx}.select` must be a list of names (or \"joints\"), got {select!r}")
        missing = [s for s in select if s not in pool]
        if missing:
            raise ProfileError(f"{where}: `{ctx}.select` names {missing}, which {sname!r} does not have; "
                               f"it has {list(pool)}")
        items = tuple(select)
        dim_names = tuple(names) if names is not None else tuple(f"{prefix}.{i}" for i in items)
        if len(dim_names) != len(items):
            raise ProfileError(f"{where}: `{ctx}.names` has {len(dim_names)} names for {len(items)} items")
        return Segment(stream=sname, field=fname, names=dim_names, items=items)

    if size == "array":
        select = seg.get("select", "joints")
        if names is not None:
            dim_names = tuple(names)
        elif select == "joints":
            dim_names = tuple(f"{prefix}.{j}" for j in joints)
        else:
            dim_names = tuple(f"{prefix}.{s}" for s in select)
        offset = seg.get("offset", 0)
        if not isinstance(offset, int) or offset < 0:
            raise ProfileError(f"{where}: `{ctx}.offset` must be an integer >= 0, got {offset!r}")
        return Segment(stream=sname, field=fname, names=dim_names, offset=offset)

    if names is None:
        raise ProfileError(f"{where}: `{ctx}`: the field {fname!r} is positional; give its {size} `names`")
    if len(names) != size:
        raise ProfileError(f"{where}: `{ctx}.names` must have {size} names for {source}, got {len(names)}")
    return Segment(stream=sname, field=fname, names=tuple(names))


def _check_names(names: tuple, ctx: str) -> None:
    bad = [n for n in names if not isinstance(n, str) or not n]
    if bad:
        raise ProfileError(f"{ctx} must be non-empty strings, got {bad}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ProfileError(f"{ctx} has duplicates {dup}")


def _typename(typ) -> str:
    if isinstance(typ, tuple):
        return " or ".join(t.__name__ for t in typ)
    return {"str": "a string", "int": "an integer", "list": "a list", "dict": "a table"}.get(typ.__name__, typ.__name__)
