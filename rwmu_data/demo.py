"""A small synthetic legged-robot log, for the README's first command and for tests and benchmarks.

The motion is analytic (sines of time), so values are known at every instant. With
``habits="real"`` it is logged the way a real robot logs: joint states and IMU at 400 Hz,
odometry at 200 Hz, contacts at 100 Hz, action and command at 50 Hz, header stamps with jitter,
dropped messages, and ``log_time`` = stamp + transport delay (monotonic per topic).
The MuJoCo robots (rwmu_rl) write through the same :class:`RobotLogWriter`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from rwmu_data.errors import ConfigError
from rwmu_data.profile import Profile, load_profile
from rwmu_data.robot_log import RobotLogWriter

NS = 1_000_000_000


@dataclass(kw_only=True)
class DemoLogConfig:
    duration_s: float = 20.0
    habits: Literal["sim", "real"] = "real"
    """"sim": every topic at 50 Hz on the frame grid, exact stamps; "real": multi-rate, jitter, drops."""
    seed: int = 0
    t0_ns: int = 1_700_000_000 * NS
    failure: bool = False
    """End the log with an ``/episode`` failure marker."""

    def __post_init__(self):
        if self.duration_s <= 0:
            raise ConfigError(f"`duration_s` must be > 0, got {self.duration_s}")
        if self.habits not in ("sim", "real"):
            raise ConfigError(f"`habits` must be 'sim' or 'real', got {self.habits!r}")


class DemoMotion:
    """Analytic state of a trotting-like quadruped as a function of time (seconds)."""

    def __init__(self, profile: Profile, seed: int = 0):
        rng = np.random.default_rng(seed)
        n = len(profile.joints)
        self.joints = profile.joints
        self.freq = rng.uniform(0.8, 1.6, n)
        self.phase = rng.uniform(0, 2 * math.pi, n)
        self.amp = rng.uniform(0.1, 0.4, n)
        self.contacts = profile.streams["contacts"].names if "contacts" in profile.streams else ()

    def joints_at(self, t: float):
        w = 2 * math.pi * self.freq
        q = self.amp * np.sin(w * t + self.phase)
        dq = self.amp * w * np.cos(w * t + self.phase)
        tau = -40.0 * q
        return q, dq, tau

    def base_at(self, t: float):
        yaw = 0.1 * math.sin(0.3 * t)
        roll = 0.05 * math.sin(1.1 * t)
        quat = np.array([math.sin(roll / 2) * math.cos(yaw / 2), -math.sin(roll / 2) * math.sin(yaw / 2),
                         math.cos(roll / 2) * math.sin(yaw / 2), math.cos(roll / 2) * math.cos(yaw / 2)])
        lin = np.array([0.5 + 0.2 * math.sin(0.5 * t), 0.1 * math.cos(0.7 * t), 0.02 * math.sin(3 * t)])
        ang = np.array([0.055 * math.cos(1.1 * t), 0.0, 0.03 * math.cos(0.3 * t)])
        pos = np.array([0.5 * t, 0.0, 0.6])
        return quat, lin, ang, pos

    def contacts_at(self, t: float):
        # Diagonal pairs alternate (trot at 1 Hz); thighs never touch.
        phase = (t % 1.0) < 0.5
        feet = [phase, not phase, not phase, phase]
        return [False] * 4 + feet if len(self.contacts) == 8 else [False] * len(self.contacts)

    def command_at(self, t: float):
        k = int(t // 5.0)  # a new command every 5 s
        return np.array([0.3 + 0.1 * (k % 3), 0.0, 0.1 * ((k % 2) * 2 - 1)])

    def action_at(self, t: float):
        q, _, _ = self.joints_at(t)
        return q + 0.05


def write_demo_log(path: str | Path, profile: Profile | str = "anymal_d", config: DemoLogConfig | None = None) -> Path:
    """Write a synthetic log of ``profile``'s default topics. Returns the path."""
    config = config or DemoLogConfig()
    profile = load_profile(profile) if isinstance(profile, str) else profile
    motion = DemoMotion(profile, config.seed)
    rng = np.random.default_rng(config.seed + 1)
    real = config.habits == "real"
    topics = {name: s.topic for name, s in profile.streams.items()}
    rates = {"joint_states": 400, "imu": 400, "odometry": 200, "contacts": 100, "command": 50, "action": 50}
    if not real:
        rates = dict.fromkeys(rates, 50)
    events: list[tuple[int, int, str, int]] = []  # (log_ns, stamp_ns, stream, tick)
    end_ns = round(config.duration_s * NS)
    for name, hz in rates.items():
        if name not in topics:
            continue
        period = NS // hz
        ticks = np.arange(end_ns // period + 1)
        stamps = ticks * period
        if real:
            stamps = stamps + rng.normal(0, 0.1e-3 * NS, len(ticks)).astype(np.int64)  # 0.1 ms clock jitter
            keep = rng.random(len(ticks)) > 0.01  # 1% dropped
            if name == "action":
                keep[:] = True  # the controller's own topic: never dropped in transport
                stamps = ticks * period + 3_000_000  # published 3 ms after the observation it answers
            delay = rng.exponential(0.5e-3 * NS, len(ticks)).astype(np.int64) + 200_000
            logs = np.maximum.accumulate(stamps + delay)
        else:
            keep = np.ones(len(ticks), dtype=bool)
            logs = stamps + (3_000_000 if name == "action" else 0)  # actions 3 ms after their frame, as real
            if name == "action":
                stamps = logs
        for i in np.flatnonzero(keep):
            events.append((int(logs[i]), int(stamps[i]), name, int(i)))
    events.sort()
    t0 = config.t0_ns
    with RobotLogWriter(path) as w:
        w.marker(t0, "start")
        for log_ns, stamp_ns, name, _ in events:
            t = stamp_ns / NS
            st, lt, topic = t0 + stamp_ns, t0 + log_ns, topics[name]
            if name == "joint_states":
                q, dq, tau = motion.joints_at(t)
                w.joint_state(topic, st, lt, motion.joints, q, dq, tau)
            elif name == "imu":
                quat, _, ang, _ = motion.base_at(t)
                w.imu(topic, st, lt, quat, ang, [0.0, 0.0, 9.81])
            elif name == "odometry":
                quat, lin, ang, pos = motion.base_at(t)
                w.odometry(topic, st, lt, pos, quat, lin, ang)
            elif name == "contacts":
                w.contacts(topic, st, lt, motion.contacts, motion.contacts_at(t))
            elif name == "command":
                c = motion.command_at(t)
                w.twist(topic, st, lt, [c[0], c[1], 0.0], [0.0, 0.0, c[2]])
            elif name == "action":
                w.array(topic, lt, motion.action_at(t))
        w.marker(t0 + end_ns + 10_000_000, "failure" if config.failure else "end")
    return Path(path)
