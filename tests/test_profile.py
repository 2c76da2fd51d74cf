"""rwmu_data.profile: the shipped layouts, user profiles, topic overrides and precise validation errors."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import pytest

from rwmu_data.errors import ProfileError, RwmuError
from rwmu_data.profile import builtin_profiles, load_profile, parse_profile

ANYMAL_JOINTS = ["LF_HAA", "LF_HFE", "LF_KFE", "RF_HAA", "RF_HFE", "RF_KFE",
                 "LH_HAA", "LH_HFE", "LH_KFE", "RH_HAA", "RH_HFE", "RH_KFE"]
ANYMAL_BODIES = ["LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH", "LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"]


def test_shipped_profiles():
    assert builtin_profiles() == ["anymal_d", "franka_reach", "unitree_g1"]


def test_anymal_d_layout_is_the_papers():
    p = load_profile("anymal_d")
    assert (p.name, p.fps, p.period_ns, p.anchor_lead_ns) == ("anymal_d", 50, 20_000_000, 2_000_000)
    assert list(p.joints) == ANYMAL_JOINTS
    assert {k: f.dim for k, f in p.features.items()} == {
        "observation.state": 45, "observation.privileged": 8, "observation.command": 3, "action": 12}
    # DESIGN.md: base lin vel (3, body), base ang vel (3, body), projected gravity (3), joint pos/vel/torque (12 each).
    assert p.features["observation.state"].names == (
        ["base_lin_vel_x_b", "base_lin_vel_y_b", "base_lin_vel_z_b",
         "base_ang_vel_x_b", "base_ang_vel_y_b", "base_ang_vel_z_b",
         "gravity_x_b", "gravity_y_b", "gravity_z_b"]
        + [f"joint_pos.{j}" for j in ANYMAL_JOINTS] + [f"joint_vel.{j}" for j in ANYMAL_JOINTS]
        + [f"joint_torque.{j}" for j in ANYMAL_JOINTS])
    # Thigh/knee contacts LF, RF, LH, RH then foot contacts in the same order.
    assert p.features["observation.privileged"].names == [f"contact.{b}" for b in ANYMAL_BODIES]
    assert p.features["observation.command"].names == ["cmd_lin_vel_x_b", "cmd_lin_vel_y_b", "cmd_ang_vel_z_b"]
    assert p.features["action"].names == [f"joint_pos_target.{j}" for j in ANYMAL_JOINTS]


def test_anymal_d_default_topics_and_methods():
    p = load_profile("anymal_d")
    got = {name: (s.topic, s.kind, s.method) for name, s in p.streams.items()}
    assert got == {
        "joint_states": ("/joint_states", "joint_state", "latest"),
        "imu": ("/imu", "imu", "latest"),
        "odometry": ("/odometry", "odometry", "latest"),
        "contacts": ("/contacts", "contact_state", "any"),
        "command": ("/cmd_vel", "twist", "latest"),
        "action": ("/policy/action", "array", "next"),
    }
    assert list(p.streams["contacts"].names) == ANYMAL_BODIES
    assert p.streams["action"].max_age_ns == 15_000_000  # 0.015 s
    assert p.topics()["/imu"] == "imu"


def test_unitree_g1_and_franka_reach_dims():
    g1 = load_profile("unitree_g1")
    assert len(g1.joints) == 29
    # state 3 + 3 + 3 + 29 * 3 = 96; privileged 26 body contacts + 2 foot heights + 2 foot speeds = 30
    assert {k: f.dim for k, f in g1.features.items()} == {
        "observation.state": 96, "observation.privileged": 30, "observation.command": 3, "action": 29}
    assert len(g1.streams["contacts"].names) == 26
    franka = load_profile("franka_reach")
    # state 7 joint pos + 7 joint vel + 3 ee position + 4 ee quaternion = 21; command 3 + 4 = 7; no privileged
    assert {k: f.dim for k, f in franka.features.items()} == {
        "observation.state": 21, "observation.command": 7, "action": 7}


@pytest.mark.parametrize("name", ["anymal_d", "unitree_g1", "franka_reach"])
def test_every_dimension_has_a_unique_name(name):
    p = load_profile(name)
    all_names = [n for f in p.features.values() for n in f.names]
    assert all(isinstance(n, str) and n for n in all_names)
    assert len(set(all_names)) == len(all_names)  # unique within and across features
    for f in p.features.values():
        assert len(f.names) == f.dim


USER_TOML = """
name = "two_link"
fps = 100
joints = ["shoulder", "elbow"]

[streams.arm]
topic = "/arm/joint_states"
kind = "joint_state"
max_age_s = 0.01

[streams.targets]
topic = "/arm/targets"
kind = "array"
method = "next"
max_age_s = 0.005

[features."observation.state"]
segments = [
  { source = "arm.position", prefix = "q" },
  { source = "arm.velocity", select = ["elbow"], names = ["elbow_vel"] },
]

[features.action]
segments = [ { source = "targets.data", prefix = "target", select = "joints", offset = 1 } ]
"""


def test_user_toml_from_a_path(tmp_path):
    path = tmp_path / "two_link.toml"
    path.write_text(USER_TOML)
    p = load_profile(path)
    assert (p.name, p.robot_type, p.task, p.fps, p.period_ns) == ("two_link", "two_link", "two_link", 100, 10_000_000)
    assert p.path == str(path) and p.raw["streams"]["arm"]["topic"] == "/arm/joint_states"
    assert p.features["observation.state"].names == ["q.shoulder", "q.elbow", "elbow_vel"]
    assert p.features["action"].names == ["target.shoulder", "target.elbow"]
    assert p.features["action"].segments[0].offset == 1
    assert p.streams["arm"].method == "latest"  # the default
    assert load_profile(str(path)).features["observation.state"].dim == 3  # a str path works too


def test_topic_overrides(tmp_path):
    p = load_profile("anymal_d", {"imu": "/sensors/imu", "action": "/controller/targets"})
    assert p.streams["imu"].topic == "/sensors/imu" and p.streams["action"].topic == "/controller/targets"
    assert p.topics()["/sensors/imu"] == "imu" and "/imu" not in p.topics()
    assert p.raw["streams"]["imu"]["topic"] == "/sensors/imu"  # lineage records the topic actually used
    assert load_profile("anymal_d").streams["imu"].topic == "/imu"  # the shipped profile is untouched
    path = tmp_path / "two_link.toml"
    path.write_text(USER_TOML)
    assert load_profile(path, {"arm": "/j"}).streams["arm"].topic == "/j"


def test_topic_override_errors():
    with pytest.raises(ProfileError, match=r"unknown stream 'lidar'; streams are \['action', 'command'"):
        load_profile("anymal_d", {"lidar": "/points"})
    with pytest.raises(ProfileError, match=r"topic '/odometry' is used by both streams 'imu' and 'odometry'"):
        load_profile("anymal_d", {"imu": "/odometry"})


def test_file_errors(tmp_path):
    with pytest.raises(ProfileError, match=r"profile file '.*nope\.toml' does not exist"):
        load_profile(tmp_path / "nope.toml")
    with pytest.raises(ProfileError, match=r"unknown profile 'anymal_z'; shipped profiles are \['anymal_d', "
                                           r"'franka_reach', 'unitree_g1'\], or pass the path of your own \.toml"):
        load_profile("anymal_z")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ProfileError, match=r"bad\.toml: not valid TOML"):
        load_profile(bad)


def anymal_raw() -> dict:
    return tomllib.loads((resources.files("rwmu_data") / "profiles" / "anymal_d.toml").read_text())


def set_path(raw: dict, path: str, value) -> None:
    """``set_path(raw, "streams.imu.kind", "lidar")``; list items as ``segments.0``; value ``DEL`` deletes."""
    *parents, last = path.split("|")
    node = raw
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    if value is DEL:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


DEL = object()
STATE = 'features."observation.state".segments'

# (path to change ("|"-separated), new value, the message must contain)
BAD_PROFILES = [
    # unknown stream kind / method
    ("streams|imu|kind", "lidar", ("`streams.imu.kind` must be one of ['array', 'contact_state', 'imu', 'joint_state', "
                                  "'odometry', 'pose', 'twist'], got 'lidar'")),
    ("streams|imu|method", "slerp", "`streams.imu.method` must be one of ['latest', 'any', 'next'], got 'slerp'"),
    ("streams|imu|method", "any", "`streams.imu.method` \"any\" only applies to contact_state streams, not 'imu'"),
    # unknown fields, at every level
    ("fsp", 50, "unknown top-level fields ['fsp']"),
    ("streams|imu|rate_hz", 400, "`streams.imu` has unknown fields ['rate_hz']"),
    ("features|observation.state|segments|0|scale", 2.0, f"`{STATE}[0]` has unknown fields ['scale']"),
    ("features|action|dtype", "float64", "`features.\"action\"` must be a table with only `segments`"),
    ("features|observation.image", {"segments": []}, "unknown feature `features.observation.image`"),
    ("features|observation.state|segments|0|source", "odometry.acceleration",
     f"`{STATE}[0].source`: a odometry stream has fields"),
    # wrong names count
    ("features|observation.state|segments|0|names", ["vx", "vy"],
     f"`{STATE}[0].names` must have 3 names for odometry.linear_velocity, got 2"),
    ("features|observation.state|segments|3|names", ["q0", "q1"], f"`{STATE}[3]` needs exactly one of `names`"),
    ("features|observation.state|segments|3|select", ["LF_HAA", "TAIL"],
     f"`{STATE}[3].select` names ['TAIL'], which 'joint_states' does not have"),
    ("features|observation.state|segments|1|names", ["base_lin_vel_x_b", "base_lin_vel_y_b", "base_lin_vel_z_b"],
     ("dimension names of `observation.state` has duplicates ['base_lin_vel_x_b', 'base_lin_vel_y_b', "
     "'base_lin_vel_z_b']")),
    ("joints|1", "LF_HAA", "`joints` has duplicates ['LF_HAA']"),
    # duplicate topic
    ("streams|odometry|topic", "/imu", "topic '/imu' is used by both streams 'imu' and 'odometry'"),
    # bad fps
    ("fps", 0, "`fps` must be a positive divisor of 1e9 (exact ns grid), got 0"),
    ("fps", 3, "`fps` must be a positive divisor of 1e9 (exact ns grid), got 3"),  # 1e9 / 3 ns is not an integer
    ("fps", 7, "`fps` must be a positive divisor of 1e9 (exact ns grid), got 7"),
    ("fps", "50", "`fps` must be an integer, got '50'"),
    ("fps", 50.0, "`fps` must be an integer, got 50.0"),
    ("fps", True, "`fps` must be an integer, got True"),
    ("anchor_lead_s", 0.02, "`anchor_lead_s` must be in [0, 1/fps), got 0.02"),  # 1/50 s itself is out
    # missing required parts
    ("features|action", DEL, "the feature `features.\"action\"` is required"),
    ("features|observation.state", DEL, "the feature `features.\"observation.state\"` is required"),
    ("streams|imu|max_age_s", DEL, "streams.imu is missing the field `max_age_s`"),
    ("streams|imu|topic", DEL, "streams.imu is missing the field `topic`"),
    ("joints", DEL, "the profile is missing the field `joints`"),
    ("streams|contacts|names", DEL, "`streams.contacts.names` must list the contact bodies"),
    # wrong values and types
    ("streams|imu|max_age_s", 0, "`streams.imu.max_age_s` must be > 0, got 0"),
    ("streams|imu|max_age_s", True, "`streams.imu.max_age_s` must be int or float, got True"),
    ("streams|imu|max_age_s", "20ms", "`streams.imu.max_age_s` must be int or float, got '20ms'"),
    ("streams|imu", 3, "`streams.imu` must be a table, got 3"),
    ("features|observation.state|segments|0", "odometry.linear_velocity", f"`{STATE}[0]` must be a table"),
    ("features|observation.state|segments|0|source", "odometry", f"`{STATE}[0].source` must be \"stream.field\""),
    ("features|observation.state|segments|0|source", "lidar.points",
     f"`{STATE}[0].source` names unknown stream 'lidar'"),
    ("features|observation.state|segments|1|prefix", "w", f"`{STATE}[1]` needs exactly one of `names`"),
    ("features|action|segments|0|offset", -1, "`features.\"action\".segments[0].offset` must be an integer >= 0"),
    ("streams|lidar", {"topic": "/points", "kind": "array", "max_age_s": 0.1}, "streams ['lidar'] feed no feature"),
]


@pytest.mark.parametrize("path, value, message", BAD_PROFILES,
                         ids=[f"{p}={'DEL' if v is DEL else v!r}"[:60] for p, v, _ in BAD_PROFILES])
def test_validation_errors_name_the_field(path, value, message):
    raw = copy.deepcopy(anymal_raw())
    set_path(raw, path, value)
    with pytest.raises(ProfileError) as err:
        parse_profile(raw, "my_robot.toml")
    text = str(err.value)
    assert text.startswith("my_robot.toml: ") and "\n" not in text
    assert message in text
    assert isinstance(err.value, RwmuError)


def test_the_unmodified_raw_profile_parses():
    # The baseline of the table above: every failure comes from its one change.
    assert parse_profile(anymal_raw(), "my_robot.toml").features["action"].dim == 12


def test_positional_field_with_a_prefix_asks_for_names():
    raw = anymal_raw()
    seg = raw["features"]["observation.state"]["segments"][1]  # imu.angular_velocity
    del seg["names"]
    seg["prefix"] = "w"
    with pytest.raises(ProfileError, match=r"the field 'angular_velocity' is positional; give its 3 `names`"):
        parse_profile(raw, "my_robot.toml")


def test_quat_reference_sets_the_canonical_hemisphere():
    import numpy as np

    from rwmu_data.streams import canonical_quat

    arm = load_profile("franka_reach")
    assert arm.streams["ee_pose"].quat_reference == (1.0, 0.0, 0.0, 0.0)
    assert load_profile("anymal_d").streams["imu"].quat_reference == (0.0, 0.0, 0.0, 1.0)
    # Tool down tilted both ways across w = 0: the tool-down reference keeps x > 0 (continuous numbers),
    # the w >= 0 rule would flip the second one to (-0.99, 0, 0, 0.1).
    q = np.array([[0.99, 0.0, 0.0, 0.1], [0.99, 0.0, 0.0, -0.1]])
    np.testing.assert_array_equal(canonical_quat(q, (1.0, 0.0, 0.0, 0.0)), q)
    np.testing.assert_array_equal(canonical_quat(q)[1], -q[1])
