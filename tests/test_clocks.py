"""Clock habits of real drivers: unset header stamps, and robot clocks that disagree with the recorder's."""

import logging

import numpy as np

from rwmu_data.ingest import read_log
from rwmu_data.robot_log import RobotLogWriter

T0 = 1_700_000_000 * 1_000_000_000
MS = 1_000_000
JOINTS = ("LF_HAA", "LF_HFE", "LF_KFE", "RF_HAA", "RF_HFE", "RF_KFE",
          "LH_HAA", "LH_HFE", "LH_KFE", "RH_HAA", "RH_HFE", "RH_KFE")
BODIES = ("LF_THIGH", "RF_THIGH", "LH_THIGH", "RH_THIGH", "LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")


def write_log(path, *, joint_stamp, offset_ms=0.0, frames=80):
    """Every topic at 50 Hz; sensors stamped by the robot clock (``offset_ms`` ahead of the recorder)."""
    with RobotLogWriter(path) as w:
        for k in range(frames):
            t = T0 + k * 20 * MS
            st = t + round(offset_ms * MS)
            w.joint_state("/joint_states", joint_stamp(k, st), t, JOINTS, np.full(12, k), np.zeros(12), np.zeros(12))
            w.imu("/imu", st, t, (0, 0, 0, 1), (0, 0, 0), (0, 0, 9.81))
            w.odometry("/odometry", st, t, (0, 0, 0), (0, 0, 0, 1), (0, 0, 0), (0, 0, 0))
            w.contacts("/contacts", st, t, BODIES, [False] * 8)
            w.twist("/cmd_vel", st, t, (0, 0, 0), (0, 0, 0))
            w.array("/policy/action", t + 3 * MS, np.zeros(12))
    return path


def test_unset_header_stamps_fall_back_to_log_time(tmp_path, anymal):
    path = write_log(tmp_path / "zero.mcap", joint_stamp=lambda k, st: 0)
    episodes, report = read_log(path, anymal)
    assert report.timeline["joint_states"] == "log" and report.timeline["imu"] == "header"
    # Frame k sits 2 ms before action k (at t_k + 3 ms); joint state k (log time t_k) is its as-of sample.
    np.testing.assert_array_equal(episodes[0].data["observation.state"][:, 9], np.arange(len(episodes[0])))


def test_disagreeing_clocks_are_measured_and_warned(tmp_path, anymal, caplog):
    path = write_log(tmp_path / "skew.mcap", joint_stamp=lambda k, st: st, offset_ms=-40.0)
    with caplog.at_level(logging.WARNING):
        _, report = read_log(path, anymal)
    assert report.clock_offset_ms["imu"] == 40.0  # log_time - stamp: the robot clock is 40 ms behind
    assert "clocks disagree" in caplog.text and "action" in caplog.text


def test_agreeing_clocks_do_not_warn(tmp_path, anymal, caplog):
    path = write_log(tmp_path / "ok.mcap", joint_stamp=lambda k, st: st)
    with caplog.at_level(logging.WARNING):
        _, report = read_log(path, anymal)
    assert report.clock_offset_ms["imu"] == 0.0 and "clocks disagree" not in caplog.text
