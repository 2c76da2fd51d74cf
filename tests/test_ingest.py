"""rwmu_data.ingest: MCAP logs written the way robots write them -> frames checked exactly, by hand.

Every message's values encode its own stamp (below, ``s`` = the stamp in ms after ``T0``), so the
sample a frame must use, and hence the frame's numbers, can be worked out by hand:

- joint states (400 Hz), profile joint j (0..11):  position s + j/16, velocity -(s + j/16), effort 1000 + s + j/16
- IMU (400 Hz):        angular velocity (s, 0.5, -s); orientation chosen per test (default identity)
- odometry (200 Hz):   twist linear (s, -s, 0.25) in the body frame; pose orientation yawed 90 degrees
- contacts (100 Hz):   the bodies named in `touching` are in contact
- command (50 Hz):     TwistStamped linear (s, s + 0.25, 111), angular (222, 333, s + 0.5)
- action (50 Hz):      Float64MultiArray, no header (log_time timeline), data j = l + j/16 for log time l

Stamps and values are multiples of 1/8 ms, exact in float32, so most comparisons are exact.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from numpy.testing import assert_allclose, assert_array_equal

from rwmu_data.errors import IngestError
from rwmu_data.ingest import IngestConfig, read_log
from rwmu_data.mcap_io import McapLog
from rwmu_data.profile import load_profile
from rwmu_data.robot_log import RobotLogWriter

NS_PER_MS = 1_000_000
# Third-party MCAP recordings (rosbag2, lichtblick) shared by the workspace; absent in a bare checkout.
FIXTURES_MCAP = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "mcap"
T0_NS = 1_700_000_000 * 1_000_000_000  # 2023-11-14T22:13:20Z: a wall-clock epoch, as robots stamp

JOINTS = ("LF_HAA", "LF_HFE", "LF_KFE", "RF_HAA", "RF_HFE", "RF_KFE",
          "LH_HAA", "LH_HFE", "LH_KFE", "RH_HAA", "RH_HFE", "RH_KFE")
# The order a driver publishes in: shuffled, plus a joint the profile does not know (ignored).
MSG_JOINTS = ("RH_KFE", "LF_HFE", "GRIPPER", "LH_HAA", "RF_KFE", "LF_HAA", "RH_HAA",
              "LH_KFE", "RF_HAA", "LF_KFE", "RH_HFE", "LH_HFE", "RF_HFE")
BODIES = ("LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH", "LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
MSG_BODIES = ("RH_FOOT", "LF_THIGH", "LH_FOOT", "RF_THIGH", "LF_FOOT", "RH_THIGH", "RF_FOOT", "LH_THIGH")

H = math.sqrt(0.5)
IDENTITY = (0.0, 0.0, 0.0, 1.0)
ROLL_90 = (H, 0.0, 0.0, H)  # +90 deg about body x (x, y, z, w)
PITCH_90 = (0.0, H, 0.0, H)  # +90 deg about body y
YAW_90 = (0.0, 0.0, H, H)

J16 = np.arange(12) / 16  # the per-joint offset j/16


def ns(ms: float) -> int:
    return T0_NS + round(ms * NS_PER_MS)


class Recorder:
    """Messages of every topic, saved in log-time order as a recorder on the robot writes them.

    ``log_ms`` defaults to the stamp + 0.5 ms transport delay.
    """

    def __init__(self):
        self._msgs: list[tuple[float, int, Callable[[RobotLogWriter, int], None]]] = []

    def _add(self, log_ms: float, fn: Callable[[RobotLogWriter, int], None]) -> None:
        self._msgs.append((log_ms, len(self._msgs), fn))

    def joint_states(self, s: float, *, log_ms: float | None = None, names=MSG_JOINTS) -> None:
        pos = {n: s + j / 16 for j, n in enumerate(JOINTS)} | {"GRIPPER": 999.0}
        p = [pos[n] for n in names]
        self._add(s + 0.5 if log_ms is None else log_ms, lambda w, lt: w.joint_state(
            "/joint_states", ns(s), lt, names, p, [-x for x in p], [1000 + x for x in p]))

    def imu(self, s: float, *, log_ms: float | None = None, orientation=IDENTITY) -> None:
        self._add(s + 0.5 if log_ms is None else log_ms, lambda w, lt: w.imu(
            "/imu", ns(s), lt, orientation, (s, 0.5, -s), (0.0, 0.0, 9.81)))

    def odometry(self, s: float, *, log_ms: float | None = None, lin_vel=None) -> None:
        v = (s, -s, 0.25) if lin_vel is None else lin_vel
        self._add(s + 0.5 if log_ms is None else log_ms, lambda w, lt: w.odometry(
            "/odometry", ns(s), lt, (1.0, 2.0, 3.0), YAW_90, v, (7.0, 8.0, 9.0)))

    def contacts(self, s: float, *, log_ms: float | None = None, touching=()) -> None:
        flags = [b in touching for b in MSG_BODIES]
        self._add(s + 0.5 if log_ms is None else log_ms, lambda w, lt: w.contacts(
            "/contacts", ns(s), lt, MSG_BODIES, flags, [100.0 * f for f in flags]))

    def command(self, s: float, *, log_ms: float | None = None) -> None:
        self._add(s + 0.5 if log_ms is None else log_ms, lambda w, lt: w.twist(
            "/cmd_vel", ns(s), lt, (s, s + 0.25, 111.0), (222.0, 333.0, s + 0.5)))

    def action(self, log_ms: float) -> None:
        self._add(log_ms, lambda w, lt: w.array("/policy/action", lt, log_ms + J16))

    def marker(self, log_ms: float, text: str) -> None:
        self._add(log_ms, lambda w, lt: w.marker(lt, text))

    def message(self, topic: str, datatype: str, msg: dict, log_ms: float) -> None:
        self._add(log_ms, lambda w, lt: w.write(topic, datatype, msg, lt))

    def save(self, path: Path, chunk_size: int = 1024 * 1024) -> Path:
        with RobotLogWriter(path, chunk_size=chunk_size) as w:
            for log_ms, _, fn in sorted(self._msgs, key=lambda m: m[:2]):
                fn(w, ns(log_ms))
        return path


PERIODS_MS = {"joint_states": 2.5, "imu": 2.5, "odometry": 5.0, "contacts": 10.0, "command": 20.0}


def regular(rec: Recorder, start_ms: float, end_ms: float, skip=(), drop: Callable[[str, float], bool] | None = None):
    """Every stream at its nominal rate with exact stamps in [start, end]; an action 3 ms after each 20 ms tick."""
    for name, period in PERIODS_MS.items():
        if name in skip:
            continue
        for k in range(round((end_ms - start_ms) / period) + 1):
            s = start_ms + k * period
            if drop is None or not drop(name, s):
                getattr(rec, name)(s)
    if "action" not in skip:
        for k in range(round((end_ms - start_ms) / 20) + 1):
            rec.action(start_ms + 3 + 20 * k)


def state_row(odom_s: float, imu_s: float, gravity, joint_s: float, odom_x: float | None = None) -> np.ndarray:
    """observation.state [45] for the samples stamped odom_s, imu_s, joint_s (see the module docstring)."""
    x = odom_s if odom_x is None else odom_x
    return np.concatenate([[x, -x, 0.25], [imu_s, 0.5, -imu_s], gravity,
                           joint_s + J16, -(joint_s + J16), 1000 + joint_s + J16])


def assert_state_equal(actual: np.ndarray, expected: np.ndarray) -> None:
    """Exact, except projected gravity (cols 6:9): sqrt(0.5)**2 is not exactly 0.5 in floating point."""
    expected = np.asarray(expected, dtype=np.float64).astype(np.float32)
    keep = np.r_[0:6, 9:45]
    assert_array_equal(actual[:, keep], expected[:, keep])
    assert_allclose(actual[:, 6:9], expected[:, 6:9], rtol=0, atol=1e-6)


def contact_row(*touching: str) -> list[float]:
    return [1.0 if b in touching else 0.0 for b in BODIES]


# --- the main log: every robot habit at once ---------------------------------------------------------


def write_habits_log(path: Path) -> Path:
    """Two spans of 120 ms separated by a 1 s silence; the first holds every habit, in ms after T0:

    - joint states: header-stamp jitter (-0.125, 0, +0.125) by k % 3; the one at 40.0 is lost; an extra
      message stamped exactly 41.0 lacks LF_HAA (rejected); names shuffled in every message
    - IMU: 37.5 arrives after 40.0 (log order != stamp order); the one due at 80.0 is stamped 81.5;
      orientation identity before 50 ms, rolled +90 deg in [50, 90), pitched +90 deg from 90 on
    - odometry: 60.0 is sent twice, the later copy carries velocity x 60.25 (the one to keep)
    - contacts: the one due at 20 is stamped 21.0; 90 and 100 are lost; LH_THIGH at 0, RF_FOOT at 21.0,
      LF_FOOT at 30, RH_FOOT at 80
    """
    rec = Recorder()
    jitter = (-0.125, 0.0, 0.125)
    for k in range(49):  # 400 Hz: nominal 0, 2.5, ..., 120
        nominal = 2.5 * k
        if nominal != 40.0:
            rec.joint_states(nominal + jitter[k % 3])
        imu_stamp = 81.5 if nominal == 80.0 else nominal
        orientation = IDENTITY if imu_stamp < 50 else ROLL_90 if imu_stamp < 90 else PITCH_90
        rec.imu(imu_stamp, orientation=orientation, log_ms=40.75 if nominal == 37.5 else None)
    rec.joint_states(41.0, names=tuple(n for n in MSG_JOINTS if n != "LF_HAA"))
    for k in range(25):  # 200 Hz
        rec.odometry(5.0 * k)
    rec.odometry(60.0, log_ms=61.0, lin_vel=(60.25, -60.25, 0.25))
    touching = {0: {"LH_THIGH"}, 20: {"RF_FOOT"}, 30: {"LF_FOOT"}, 80: {"RH_FOOT"}}
    for k in range(13):  # 100 Hz
        nominal = 10 * k
        if nominal not in (90, 100):
            rec.contacts(21.0 if nominal == 20 else nominal, touching=touching.get(nominal, ()))
    for k in range(7):  # 50 Hz
        rec.command(20.0 * k)
        rec.action(3.0 + 20 * k)
    regular(rec, 1200, 1320)  # the second span: 1077 ms after the last message of the first
    return rec.save(path)


@pytest.fixture(scope="module")
def habits(tmp_path_factory, anymal):
    path = write_habits_log(tmp_path_factory.mktemp("habits") / "habits.mcap")
    return read_log(path, anymal, IngestConfig(min_frames=6))


def test_grid_is_anchored_before_the_first_action_and_gaps_split_episodes(habits):
    episodes, report = habits
    # First span: as-of streams start at max(-0.125, 0, 0, 0, 0) = 0 ms; the first action at or after
    # 0 + 2 ms lead is the one at 3 ms -> t0 = 3 - 2 = 1 ms. The grid ends at the last action frame, the
    # last action (123) less the lead: frames 1, 21, ..., 121 -> 7 frames, one per action; the as-of streams
    # serve frame 121 from their last samples (joint 119.875, imu, odometry, contacts and command at 120).
    # Second span (silence 123 -> 1200 ms > gap 0.5 s): t0 = 1203 - 2 = 1201, last action 1323:
    # frames 1201 .. 1321 -> 7 frames.
    assert [len(e) for e in episodes] == [7, 7]
    assert [e.meta["t0_ns"] for e in episodes] == [T0_NS + 1 * NS_PER_MS, T0_NS + 1201 * NS_PER_MS]
    assert (report.segments, report.episodes, report.frames, report.dropped_short_episodes) == (2, 2, 14, 0)
    assert report.dropped_frames == {}
    for e in episodes:
        assert not e.data["next.done"].any() and e.data["next.done"].dtype == bool
        assert e.meta["source"]["file"] == "habits.mcap" and len(e.meta["source"]["sha256"]) == 64


def test_state_takes_the_as_of_sample_of_every_stream(habits):
    ep = habits[0][0]
    # Samples at or before each frame (ms); see write_habits_log:
    #   frame:    1       21      41      61      81      101     121
    #   odom:     0       20      40      60*     80      100     120   (* the re-sent copy: x = 60.25)
    #   imu:      0       20      40      60      77.5**  100     120   (** 80.0 is stamped 81.5: after frame 81)
    #   orient:   id      id      id      roll    roll    pitch   pitch
    #   joints:  -0.125   20.125  37.375  59.875  80.125  100.0   119.875 (jitter -0.125, +0.125 (k=8), 40.0
    #                                                               lost -> 37.5 - 0.125 (k=15); 41.0 rejected)
    # Projected gravity R^T (0, 0, -1): identity -> (0, 0, -1); roll +90: R^T = [[1,0,0],[0,0,1],[0,-1,0]]
    # -> (0, -1, 0); pitch +90: R^T = [[0,0,-1],[0,1,0],[1,0,0]] -> (1, 0, 0).
    down, roll, pitch = (0, 0, -1), (0, -1, 0), (1, 0, 0)
    expected = np.stack([
        state_row(0, 0, down, -0.125),
        state_row(20, 20, down, 20.125),
        state_row(40, 40, down, 37.375),
        state_row(60, 60, roll, 59.875, odom_x=60.25),
        state_row(80, 77.5, roll, 80.125),
        state_row(100, 100, pitch, 100.0),
        state_row(120, 120, pitch, 119.875),
    ])
    assert ep.data["observation.state"].dtype == np.float32
    assert_state_equal(ep.data["observation.state"], expected)


def test_body_velocity_is_the_odometry_twist_unrotated(habits):
    # nav_msgs/Odometry carries its twist in the child (body) frame: with the base yawed 90 deg, the
    # body-frame velocity (20, -20, 0.25) must come through as is, not rotated to (20, 20, 0.25).
    assert_array_equal(habits[0][0].data["observation.state"][1, 0:3], np.float32([20, -20, 0.25]))


def test_contacts_are_any_within_the_frame_interval(habits):
    ep = habits[0][0]
    # Contact samples (ms): 0 {LH_THIGH}, 10, 21.0 {RF_FOOT}, 30 {LF_FOOT}, 40, ..., 80 {RH_FOOT}, 110, 120.
    #   frame 1:   (-19, 1]  = {0}             -> LH_THIGH
    #   frame 21:  (1, 21]   = {10, 21.0}      -> RF_FOOT (21.0 at the frame time counts)
    #   frame 41:  (21, 41]  = {30, 40}        -> LF_FOOT (21.0 is outside: the interval is open on the left)
    #   frame 61:  (41, 61]  = {50, 60}        -> none
    #   frame 81:  (61, 81]  = {70, 80}        -> RH_FOOT
    #   frame 101: (81, 101] = {} (90, 100 lost) -> latest, 80 (age 21 ms <= 30) -> RH_FOOT
    #   frame 121: (101, 121] = {110, 120}     -> none
    expected = np.float32([contact_row("LH_THIGH"), contact_row("RF_FOOT"), contact_row("LF_FOOT"),
                           contact_row(), contact_row("RH_FOOT"), contact_row("RH_FOOT"), contact_row()])
    assert_array_equal(ep.data["observation.privileged"], expected)


def test_command_and_action(habits):
    ep = habits[0][0]
    # Command, latest (frame f uses the one stamped f - 1): planar = (lin.x, lin.y, ang.z) = (s, s + .25, s + .5)
    s = np.array([0, 20, 40, 60, 80, 100, 120], dtype=np.float64)[:, None]
    assert_array_equal(ep.data["observation.command"], np.hstack([s, s + 0.25, s + 0.5]).astype(np.float32))
    # Action, next (frame f uses the one logged at f + 2): data j = (f + 2) + j/16, in profile joint order.
    assert_array_equal(ep.data["action"], (s + 3 + J16).astype(np.float32))


def test_second_episode_after_the_gap(habits):
    ep = habits[0][1]
    # Frame 1201: joints, IMU, odometry stamped 1200 (no jitter in this span), action logged at 1203.
    assert_state_equal(ep.data["observation.state"][:1], state_row(1200, 1200, (0, 0, -1), 1200)[None])
    assert_array_equal(ep.data["action"][0], np.float32(1203 + J16))
    assert_array_equal(ep.data["observation.command"][-1], np.float32([1320, 1320.25, 1320.5]))


def test_report_counts_sorting_duplicates_rejections_and_timelines(habits):
    report = habits[1]
    # Messages: joints 49 - 1 lost + 1 rejected + 49; IMU 49 + 49; odometry 25 + 1 copy + 25;
    # contacts 13 - 2 lost + 13; command and action 7 + 7; no /episode.
    assert report.messages == {"/joint_states": 98, "/imu": 98, "/odometry": 51, "/contacts": 24,
                               "/cmd_vel": 14, "/policy/action": 14}
    # IMU arrival order ... 35.0, 40.0, 37.5, 42.5 ...: one sample earlier than its predecessor.
    # Odometry 60.0 twice: one duplicate (equal stamps are not out of order).
    assert report.sorting["imu"] == {"out_of_order": 1, "duplicates": 0}
    assert report.sorting["odometry"] == {"out_of_order": 0, "duplicates": 1}
    for name in ("joint_states", "contacts", "command", "action"):
        assert report.sorting[name] == {"out_of_order": 0, "duplicates": 0}
    assert report.rejected == {"joint_states": {"message lacks ['LF_HAA']": 1}}
    assert report.timeline == {"joint_states": "header", "imu": "header", "odometry": "header",
                               "contacts": "header", "command": "header", "action": "log"}
    assert report.skipped_channels == {} and report.truncation is None


def test_sync_report_of_the_habits_episode(habits):
    sync = habits[0][0].meta["sync"]
    assert sync["grid_frames"] == 7 and sync["match_rate"] == 1.0
    st = sync["staleness_ms"]
    # Contacts: in-interval frames are fresh (0); frame 101 fell back to the 80 ms sample: 21 ms.
    # [0, 0, 0, 0, 0, 21, 0]: p50 0; p95 at rank 0.95 * 6 = 5.7: 0 + 0.7 * (21 - 0) = 14.7; max 21.
    assert st["contacts"] == {"p50": 0.0, "p95": pytest.approx(14.7, abs=1e-3), "max": 21.0}
    # IMU ages: 1, 1, 1, 1, 81 - 77.5 = 3.5, 1, 1 -> p50 1; p95 1 + 0.7 * (3.5 - 1) = 2.75; max 3.5.
    assert st["imu"] == {"p50": 1.0, "p95": pytest.approx(2.75, abs=1e-3), "max": 3.5}
    # Joints: 1 + .125, 21 - 20.125, 41 - 37.375, 61 - 59.875, 81 - 80.125, 101 - 100, 121 - 119.875
    #       = 1.125, 0.875, 3.625, 1.125, 0.875, 1.0, 1.125; sorted .875 .875 1 1.125 1.125 1.125 3.625:
    # p50 1.125; p95 1.125 + 0.7 * (3.625 - 1.125) = 2.875; max 3.625.
    assert st["joint_states"] == {"p50": 1.125, "p95": pytest.approx(2.875, abs=1e-3), "max": 3.625}
    # Actions come 2 ms after every frame; odometry and command are 1 ms old at every frame.
    assert st["action"] == {"p50": 2.0, "p95": 2.0, "max": 2.0}
    assert st["odometry"] == st["command"] == {"p50": 1.0, "p95": 1.0, "max": 1.0}


# --- episode markers, short episodes, stale frames -----------------------------------------------------


def test_episode_markers_set_done_on_the_last_frame_of_a_failed_episode_only(tmp_path, anymal):
    rec = Recorder()
    # Joint states fall silent between 180 and 210 ms (182.5 .. 207.5 lost): a stale frame inside the failed span.
    regular(rec, 0, 450, drop=lambda name, s: name == "joint_states" and 180 < s < 210)
    for log_ms, text in ((0, "start"), (110, "end"), (130, "start"), (330, "failure"), (400, "start"),
                         (450, "failure")):
        rec.marker(log_ms, text)
    episodes, report = read_log(rec.save(tmp_path / "markers.mcap"), anymal, IngestConfig(min_frames=3))
    # [0, 110] "end":     t0 = 3 - 2 = 1; runs to the last action frame, 103 - 2: frames 1 .. 101 -> 6
    # [130, 330] failure: as-of streams start at max(130, command 140) = 140; action 143 -> t0 = 141; a failed
    #                     span's grid runs to its last action frame: min(330, action 323, as-of streams' last
    #                     sample + max age) = 323: frames 141 .. 321 -> 10, of which frame 201 is stale (joint
    #                     state 180, 21 ms > 20 ms old): runs 141 .. 181 (3 frames, cut, not failed) and
    #                     221 .. 321 (6 frames: failed). The actions run up to the marker here, so the frame after
    #                     the last action (341) lies past it and the failure sits on frame 321.
    # [400, 450] failure: t0 = 403 - 2 = 401; last action 443: frames 401, 421, 441 -> 3, kept, failed
    # Nothing between 110 and 130 or 330 and 400 (outside start/end pairs) is used.
    assert [len(e) for e in episodes] == [6, 3, 6, 3]
    assert [e.meta["t0_ns"] for e in episodes] == [T0_NS + ms * NS_PER_MS for ms in (1, 141, 221, 401)]
    assert [e.meta["outcome"] for e in episodes] == ["end", "cut", "failure", "failure"]
    assert_array_equal(episodes[0].data["next.done"], [False] * 6)
    assert_array_equal(episodes[1].data["next.done"], [False] * 3)
    assert_array_equal(episodes[2].data["next.done"], [False] * 5 + [True])
    assert_array_equal(episodes[3].data["next.done"], [False, False, True])
    assert (report.segments, report.episodes, report.frames) == (3, 4, 18)
    assert report.dropped_short_episodes == 0
    assert report.dropped_frames == {"joint_states stale (> 20 ms)": 1}
    assert report.messages["/episode"] == 6
    # Frame 321, the failed episode's last: sensors stamped 320, action logged at 323.
    assert_state_equal(episodes[2].data["observation.state"][-1:], state_row(320, 320, (0, 0, -1), 320)[None])
    assert_array_equal(episodes[2].data["action"][-1], np.float32(323 + J16))


def test_failed_episode_ends_on_the_observed_fallen_frame_with_the_last_action_held(tmp_path, anymal):
    rec = Recorder()
    # The controller stops at its last action (163, answering frame 161); the sensors log on until the marker.
    regular(rec, 0, 200, skip=("action",))
    for k in range(9):
        rec.action(3 + 20 * k)
    rec.marker(0, "start")
    rec.marker(200, "failure")
    episodes, _ = read_log(rec.save(tmp_path / "fall.mcap"), anymal, IngestConfig(min_frames=3))
    (ep,) = episodes
    # Frames 1 .. 161 answered by actions 3 .. 163, then 181: the state the last action led to (sensors at 180).
    assert len(ep) == 10 and ep.meta["outcome"] == "failure"
    assert_array_equal(ep.data["next.done"], [False] * 9 + [True])
    assert_state_equal(ep.data["observation.state"][-1:], state_row(180, 180, (0, 0, -1), 180)[None])
    assert_array_equal(ep.data["action"][-2:], np.float32([163 + J16, 163 + J16]))


def test_stale_frame_splits_an_episode_and_the_sync_report_counts_it(tmp_path, anymal):
    rec = Recorder()
    # Joint states fall silent between 40 and 70 ms (42.5 .. 67.5 lost); everything else is regular.
    regular(rec, 0, 220, drop=lambda name, s: name == "joint_states" and 40 < s < 70)
    episodes, report = read_log(rec.save(tmp_path / "stale.mcap"), anymal, IngestConfig(min_frames=4))
    # Grid: t0 = 1, up to the last action frame (223 - 2): frames 1, 21, ..., 221 -> 12.
    # Frame 61: the latest joint state is 40.0, 21 ms old > 20 ms -> invalid (frames 41 and 81 are fine).
    # Runs of valid frames: [1, 21, 41] (3 < 4: dropped) and [81 .. 221] (8 frames).
    assert [len(e) for e in episodes] == [8]
    ep = episodes[0]
    assert ep.meta["t0_ns"] == T0_NS + 81 * NS_PER_MS
    assert ep.meta["outcome"] == "cut"
    # 11 of 12 grid frames had every stream fresh: 11 / 12 = 0.91667 -> 0.9167.
    assert ep.meta["sync"]["grid_frames"] == 12 and ep.meta["sync"]["match_rate"] == 0.9167
    assert report.dropped_frames == {"joint_states stale (> 20 ms)": 1, "episode shorter than 4 frames": 3}
    assert report.dropped_short_episodes == 1
    # Kept frames 81 .. 221 use joint states 80 .. 220: 1 ms old each.
    assert ep.meta["sync"]["staleness_ms"]["joint_states"] == {"p50": 1.0, "p95": 1.0, "max": 1.0}
    assert_state_equal(ep.data["observation.state"][:1], state_row(80, 80, (0, 0, -1), 80)[None])


def test_plain_twist_command_uses_log_time(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 220, skip=("command",))
    for k in range(12):  # geometry_msgs/Twist has no header: its timeline is log_time (s + 0.5 ms)
        s = 20.0 * k
        rec.message("/cmd_vel", "geometry_msgs/Twist", {"linear": {"x": s, "y": s + 0.25, "z": 111.0},
                                                         "angular": {"x": 222.0, "y": 333.0, "z": s + 0.5}}, s + 0.5)
    episodes, report = read_log(rec.save(tmp_path / "twist.mcap"), anymal, IngestConfig(min_frames=5))
    assert report.timeline["command"] == "log"
    # Frame 1 (t0 = 3 - 2 ms, as-of streams start at max(0, ..., command 0.5) = 0.5): the command logged at 0.5.
    # Frames 1 .. 221: each uses the command logged 0.5 ms after its tick, 20k + 0.5 <= 20k + 1.
    s = np.arange(12, dtype=np.float64)[:, None] * 20
    assert_array_equal(episodes[0].data["observation.command"], np.hstack([s, s + 0.25, s + 0.5]).astype(np.float32))
    assert episodes[0].meta["sync"]["staleness_ms"]["command"] == {"p50": 0.5, "p95": 0.5, "max": 0.5}


def test_log_timeline_ignores_header_stamps(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 220)
    (ep,), report = read_log(rec.save(tmp_path / "log.mcap"), anymal, IngestConfig(timeline="log", min_frames=5))
    assert set(report.timeline.values()) == {"log"}
    # Every sensor message is logged 0.5 ms after its stamp: at frame 20k + 1 the latest is logged at 20k + 0.5
    # (stamped 20k), so the values match the header timeline and every as-of age is 1 - 0.5 = 0.5 ms.
    assert ep.meta["t0_ns"] == T0_NS + 1 * NS_PER_MS and len(ep) == 12
    assert_state_equal(ep.data["observation.state"][1:2], state_row(20, 20, (0, 0, -1), 20)[None])
    assert ep.meta["sync"]["staleness_ms"]["joint_states"] == {"p50": 0.5, "p95": 0.5, "max": 0.5}


@pytest.mark.parametrize("kwargs, field", [({"timeline": "wall"}, "timeline"), ({"gap_s": 0}, "gap_s"),
                                           ({"gap_s": float("nan")}, "gap_s"), ({"gap_s": float("inf")}, "gap_s"),
                                           ({"min_frames": 0}, "min_frames")])
def test_ingest_config_is_validated(kwargs, field):
    with pytest.raises(IngestError, match=f"`{field}`.* must be"):
        IngestConfig(**kwargs)


# --- files that are not clean robot logs ---------------------------------------------------------------


def test_file_without_the_profile_topics_names_the_file_and_every_missing_topic(tmp_path, anymal):
    rec = Recorder()
    for k in range(5):
        rec.message("/chatter", "std_msgs/String", {"data": f"hello {k}"}, log_ms=10.0 * k)
    path = rec.save(tmp_path / "chatter.mcap")
    with pytest.raises(IngestError) as err:
        read_log(path, anymal)
    msg = str(err.value)
    assert "\n" not in msg
    assert str(path) in msg and "/chatter" in msg
    for topic in ("/joint_states", "/imu", "/odometry", "/contacts", "/cmd_vel", "/policy/action"):
        assert topic in msg


def test_one_missing_topic_is_named_alone(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 100, skip=("contacts",))
    with pytest.raises(IngestError, match=r"needs 1 topic\(s\).*/contacts \(contact_state, stream contacts\)") as err:
        read_log(rec.save(tmp_path / "no_contacts.mcap"), anymal)
    assert "/imu (" not in str(err.value)


MAGIC = b"\x89MCAP0\r\n"


@pytest.mark.parametrize("content", [b"", b"garbage, not a robot log\n" * 20, MAGIC, MAGIC + b"\xff" * 64,
                                     MAGIC + bytes(range(256)) * 4],
                         ids=["empty", "text", "magic-only", "magic-ff", "magic-bytes"])
def test_garbage_file_is_an_ingest_error(tmp_path, anymal, content):
    path = tmp_path / "garbage.mcap"
    path.write_bytes(content)
    with pytest.raises(IngestError, match="garbage.mcap"):
        read_log(path, anymal)


def test_missing_file_is_an_ingest_error(tmp_path, anymal):
    with pytest.raises(IngestError, match="no such file"):
        read_log(tmp_path / "nope.mcap", anymal)


def with_foreign_channels(src: Path, dst: Path, channels: list[dict]) -> Path:
    """Copy ``src`` into ``dst`` (low-level mcap writer) and add channels another tool wrote.

    Each channel: ``topic``, ``message_encoding``, ``schema`` (``(name, encoding, data)`` or None for
    schema id 0) and ``messages`` [(log_ns, bytes)]. Everything is written in log-time order.
    """
    records = []  # (log_time, order, channel key, data)
    with open(src, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            key = (channel.topic, channel.message_encoding, (schema.name, schema.encoding, schema.data))
            records.append((message.log_time, len(records), key, message.data))
    for ch in channels:
        key = (ch["topic"], ch["message_encoding"], ch["schema"])
        records += [(t, len(records) + i, key, data) for i, (t, data) in enumerate(ch["messages"])]
    with open(dst, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2", library="rwmu tests")
        schema_ids, channel_ids = {}, {}
        for log_time, _, key, data in sorted(records, key=lambda r: r[:2]):
            if key not in channel_ids:
                topic, encoding, schema = key
                if schema is None:
                    sid = 0  # schema-less channel
                else:
                    if schema not in schema_ids:
                        schema_ids[schema] = w.register_schema(*schema)
                    sid = schema_ids[schema]
                channel_ids[key] = w.register_channel(topic, encoding, sid)
            w.add_message(channel_ids[key], log_time=log_time, data=data, publish_time=log_time)
        w.finish()
    return dst


def test_undecodable_channels_are_skipped_and_the_rest_ingests(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 220)
    clean = rec.save(tmp_path / "clean.mcap")
    wrong = {"message_encoding": "wrong_format", "schema": ("test_msgs/msg/BasicTypes", "ros2msg", b"bool b\n"),
             "messages": [(ns(10.0 * k), b"\x00\x01\x00\x00\x01") for k in range(10)]}
    # A second /imu publisher in an encoding nothing decodes, and an undecodable /episode channel.
    path = with_foreign_channels(clean, tmp_path / "mixed.mcap",
                                 [{"topic": "/imu", **wrong}, {"topic": "/episode", **wrong}])
    expected, _ = read_log(clean, anymal, IngestConfig(min_frames=5))
    episodes, report = read_log(path, anymal, IngestConfig(min_frames=5))
    assert sorted(report.skipped_channels) == ["/episode", "/imu"]
    assert "no decoder for message encoding 'wrong_format'" in report.skipped_channels["/imu"]
    # 89 IMU messages (0 .. 220 every 2.5 ms) from the good channel; the 10 undecodable ones are not counted.
    assert report.messages["/imu"] == 89 and "/episode" not in report.messages
    assert [len(e) for e in episodes] == [len(e) for e in expected] == [12]
    for key in expected[0].data:
        assert_array_equal(episodes[0].data[key], expected[0].data[key])


def test_a_profile_topic_only_in_an_undecodable_channel_is_an_error_that_says_why(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 100, skip=("contacts",))
    clean = rec.save(tmp_path / "clean.mcap")
    path = with_foreign_channels(clean, tmp_path / "bad_contacts.mcap", [{
        "topic": "/contacts", "message_encoding": "wrong_format", "schema": None,
        "messages": [(ns(10.0 * k), b"\x00") for k in range(10)]}])
    with pytest.raises(IngestError, match=r"/contacts: no decoder for message encoding 'wrong_format'"):
        read_log(path, anymal)


TWIST_JSONSCHEMA = json.dumps({"type": "object", "title": "geometry_msgs/msg/TwistStamped", "properties": {
    "header": {"type": "object"}, "twist": {"type": "object"}}}).encode()


@pytest.mark.parametrize("schema, nsec_key", [
    (("geometry_msgs/msg/TwistStamped", "jsonschema", TWIST_JSONSCHEMA), "nanosec"),  # ROS-style stamps
    (None, "nsec"),  # schema-less, Foxglove-style stamps
], ids=["jsonschema", "no-schema"])
def test_json_encoded_command_is_decoded_and_used(tmp_path, anymal, schema, nsec_key):
    rec = Recorder()
    regular(rec, 0, 220)
    reference, _ = read_log(rec.save(tmp_path / "cdr.mcap"), anymal, IngestConfig(min_frames=5))

    rec = Recorder()
    regular(rec, 0, 220, skip=("command",))
    base = rec.save(tmp_path / "no_command.mcap")
    messages = []
    for k in range(12):  # 50 Hz, 0 .. 220 ms: the same values the CDR command carries
        s = 20.0 * k
        t = ns(s)
        msg = {"header": {"stamp": {"sec": t // 10**9, nsec_key: t % 10**9}, "frame_id": "base"},
               "twist": {"linear": {"x": s, "y": s + 0.25, "z": 111.0},
                         "angular": {"x": 222.0, "y": 333.0, "z": s + 0.5}}}
        messages.append((ns(s + 0.5), json.dumps(msg).encode()))
    path = with_foreign_channels(base, tmp_path / "json_command.mcap", [
        {"topic": "/cmd_vel", "message_encoding": "json", "schema": schema, "messages": messages}])
    episodes, report = read_log(path, anymal, IngestConfig(min_frames=5))
    assert report.skipped_channels == {} and report.messages["/cmd_vel"] == 12
    assert report.timeline["command"] == "header"
    assert [len(e) for e in episodes] == [len(e) for e in reference] == [12]
    # Frame 1 uses the command stamped 0: planar (0, 0.25, 0.5); every feature equals the CDR log's.
    assert_array_equal(episodes[0].data["observation.command"][0], np.float32([0, 0.25, 0.5]))
    for key in reference[0].data:
        assert_array_equal(episodes[0].data[key], reference[0].data[key])


def test_malformed_json_messages_are_counted_not_fatal(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 220)
    base = rec.save(tmp_path / "base.mcap")
    reference, _ = read_log(base, anymal, IngestConfig(min_frames=5))
    twist = {"linear": {"x": 0.0, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": 0.0}}
    bad_commands = [
        {"header": {"frame_id": "base"}, "twist": twist},  # a header without a stamp
        {"header": {"stamp": {"sec": 0, "nanosec": 0}}, "twist": {**twist, "linear": {"x": None, "y": 0, "z": 0}}},
        {"header": {"stamp": {"sec": 0, "nanosec": 0}}, "twist": {**twist, "linear": {"x": "fast", "y": 0, "z": 0}}},
    ]
    path = with_foreign_channels(base, tmp_path / "bad_json.mcap", [
        # A second /cmd_vel publisher (JSON) whose every message is broken, and a JSON marker that is no String.
        {"topic": "/cmd_vel", "message_encoding": "json", "schema": None,
         "messages": [(ns(5.0 + k), json.dumps(m).encode()) for k, m in enumerate(bad_commands)]},
        {"topic": "/episode", "message_encoding": "json", "schema": None,
         "messages": [(ns(0.0), json.dumps({"event": "start"}).encode())]},
    ])
    episodes, report = read_log(path, anymal, IngestConfig(min_frames=5))
    assert report.rejected["decode"] == {"/episode: marker without a `data` field": 1}
    assert sum(report.rejected["command"].values()) == 3
    assert all(k.startswith("malformed twist message") for k in report.rejected["command"])
    assert report.messages["/cmd_vel"] == 12 + 3
    # Nothing of the broken messages reached the frames (no NaN, no zero command): same as without them.
    for key in reference[0].data:
        assert_array_equal(episodes[0].data[key], reference[0].data[key])


def test_truncated_file_ingests_up_to_its_last_complete_chunk(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 1000)
    full_path = rec.save(tmp_path / "full.mcap", chunk_size=8 * 1024)  # ~30 small chunks
    (full,), full_report = read_log(full_path, anymal, IngestConfig(min_frames=5))
    assert full_report.truncation is None
    # Frames 1, 21, ..., 1001 (up to the last action frame, 1003 - 2): 51, one per action.
    assert len(full) == 51

    data = full_path.read_bytes()
    cut = tmp_path / "crashed.mcap"
    cut.write_bytes(data[: len(data) // 2])  # the recorder died mid-file: no footer, a partial chunk
    (part,), report = read_log(cut, anymal, IngestConfig(min_frames=5))
    assert report.truncation is not None and report.truncation.startswith("truncated recording")
    assert 5 <= len(part) < len(full)
    # What was recovered is exactly the start of the full recording, frame for frame.
    assert part.meta["t0_ns"] == full.meta["t0_ns"]
    for key in full.data:
        assert_array_equal(part.data[key], full.data[key][: len(part)])
    assert sum(report.messages.values()) < sum(full_report.messages.values())


# --- third-party recordings -----------------------------------------------------------------------------

FIXTURE_FILES = sorted(FIXTURES_MCAP.rglob("*.mcap")) if FIXTURES_MCAP.is_dir() else []


@pytest.mark.skipif(not FIXTURE_FILES, reason=f"no third-party MCAP fixtures at {FIXTURES_MCAP}")
@pytest.mark.parametrize("path", FIXTURE_FILES, ids=[p.name for p in FIXTURE_FILES])
def test_third_party_recordings_give_a_clean_ingest_error(path, anymal):
    with pytest.raises(IngestError, match=r"needs 6 topic\(s\) the file does not provide") as err:
        read_log(path, anymal)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.skipif(not FIXTURE_FILES, reason=f"no third-party MCAP fixtures at {FIXTURES_MCAP}")
@pytest.mark.parametrize("path", FIXTURE_FILES, ids=[p.name for p in FIXTURE_FILES])
def test_third_party_channels_mapped_onto_any_stream_never_crash(path):
    """Point each profile stream, in turn, at each channel of the file: decoding and extraction run on
    foreign messages (logs, service events, test types, JSON); the only outcome is an IngestError."""
    mlog = McapLog(path)
    for _ in mlog.messages():
        pass
    topics = sorted({c.topic for c in mlog.channels.values()})
    assert topics
    for topic in topics:
        for stream in ("joint_states", "imu", "odometry", "contacts", "command", "action"):
            with pytest.raises(IngestError):
                read_log(path, load_profile("anymal_d", {stream: topic}))


# --- impossible values (issue 38 item 2, issue 37) -------------------------------------------------------

def odd_joint_state(rec: Recorder, s: float, *, names=MSG_JOINTS, position: dict[str, float] | None = None,
                    effort: dict[str, float] | None = None) -> None:
    """A joint state like Recorder.joint_states, with some values (or names) replaced."""
    pos = {n: s + j / 16 for j, n in enumerate(JOINTS)} | {"GRIPPER": 999.0}
    p = [(position or {}).get(n, pos[n]) for n in names]
    e = [(effort or {}).get(n, 1000 + pos[n]) for n in names]
    rec._add(s + 0.5, lambda w, lt: w.joint_state("/joint_states", ns(s), lt, names, p, [-pos[n] for n in names], e))


def base_log(tmp_path: Path, anymal, extra: Callable[[Recorder], None] | None = None, name: str = "x.mcap"):
    """Frames at 1, 21, ..., 401 ms (21); each uses the joint state and IMU sample stamped 1 ms before it."""
    rec = Recorder()
    regular(rec, 0, 400)
    if extra is not None:
        extra(rec)
    return rec.save(tmp_path / name)


def test_nonfinite_frames_are_refused_with_counts_and_times_or_dropped(tmp_path, anymal):
    (reference,), _ = read_log(base_log(tmp_path, anymal, name="ref.mcap"), anymal, IngestConfig(min_frames=1))
    assert len(reference) == 21

    def poison(rec):
        odd_joint_state(rec, 100.5, position={"LF_KFE": math.nan})  # the sample of the frame at 101 ms
        odd_joint_state(rec, 140.5, effort={"RH_HAA": 1e39})  # finite in float64, inf in float32: frame 141 ms

    path = base_log(tmp_path, anymal, poison)
    with pytest.raises(IngestError, match=r"x.mcap: frames would hold non-finite values .*observation.state in 2 "
                                          r"frames \(first at 0.101 s, 0.141 s into the log") as err:
        read_log(path, anymal, IngestConfig(min_frames=1))
    assert "--drop-nonfinite" in str(err.value) and "\n" not in str(err.value)
    episodes, report = read_log(path, anymal, IngestConfig(min_frames=1, drop_nonfinite=True))
    # Frames 5 (101 ms) and 7 (141 ms) dropped: episodes of frames 0-4, 6 and 8-20, otherwise unchanged.
    assert [len(e) for e in episodes] == [5, 1, 13]
    assert report.dropped_frames["non-finite values (--drop-nonfinite)"] == 2
    assert report.nonfinite["observation.state"] == {"frames": 2, "first_t_ns": [ns(101), ns(141)]}
    kept = np.r_[0:5, 6, 8:21]
    for key in reference.data:
        assert_array_equal(np.concatenate([e.data[key] for e in episodes]), reference.data[key][kept])


def test_a_joint_named_twice_or_a_zero_quaternion_rejects_the_message(tmp_path, anymal):
    reference, _ = read_log(base_log(tmp_path, anymal, name="ref.mcap"), anymal, IngestConfig(min_frames=1))

    def odd(rec):
        # Without the check the duplicate's 55.0 would win for LF_HAA, and gravity would read upright.
        odd_joint_state(rec, 100.5, names=(*MSG_JOINTS, "LF_HAA"), position={"LF_HAA": 55.0})
        rec.imu(100.75, orientation=(0.0, 0.0, 0.0, 0.0))
        rec.imu(140.75, orientation=(0.0, 0.0, 0.0, 2.0))

    episodes, report = read_log(base_log(tmp_path, anymal, odd), anymal, IngestConfig(min_frames=1))
    assert report.rejected["joint_states"] == {"message names ['LF_HAA'] more than once": 1}
    assert report.rejected["imu"] == {
        "orientation quaternion all zero (no orientation estimate), not a unit quaternion": 1,
        "orientation quaternion of norm 2, not a unit quaternion": 1}
    for key in reference[0].data:  # the frames use the samples before the rejected ones
        assert_array_equal(episodes[0].data[key], reference[0].data[key])


def test_an_imu_without_orientation_estimates_is_an_error_that_says_why(tmp_path, anymal):
    rec = Recorder()
    regular(rec, 0, 200, skip=("imu",))
    for k in range(81):
        rec.imu(2.5 * k, orientation=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(IngestError, match=r"/imu: every message rejected \(orientation quaternion all zero"):
        read_log(rec.save(tmp_path / "noq.mcap"), anymal)
