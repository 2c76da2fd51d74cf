"""How a robot logs: topic rates, stamp jitter, dropped messages, transport delay.

``clean`` is a simulator's log: every topic once per control step, stamped exactly. ``robot`` is a real
quadruped's: joint states and IMU at 400 Hz, odometry at 200 Hz, contacts at 100 Hz, command and action at
50 Hz; header stamps jitter (publisher clock, 0.1 ms), 1% of sensor messages are dropped, and log_time
(the recorder's monotonic clock) trails the stamp by a transport delay. ``arm_robot`` is the same habits
on a 7-DoF arm: joint states at 500 Hz (every physics step), the end-effector pose at 100 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rwmu_data.errors import ConfigError

SENSOR_TOPICS = ("joint_states", "imu", "odometry", "contacts", "ee_pose")


@dataclass(kw_only=True)
class LogHabits:
    rates_hz: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENSOR_TOPICS, 50))
    """Publish rate per sensor stream; must divide the physics rate (sensors publish on physics steps)."""
    stamp_jitter_s: float = 0.0
    """Std of the publisher's stamp error (Gaussian)."""
    drop_prob: float = 0.0
    """Share of sensor messages lost in transport."""
    delay_mean_s: float = 0.0
    """Mean transport delay (exponential), added to the stamp to give log_time."""
    delay_min_s: float = 0.0
    action_delay_s: float = 0.003
    """The policy publishes its action this long after the observation it answers. Ingest places each
    frame ``anchor_lead_s`` (2 ms) before its action, so this must exceed that lead."""

    def __post_init__(self):
        for name, hz in self.rates_hz.items():
            if name not in SENSOR_TOPICS or hz <= 0:
                raise ConfigError(f"`rates_hz` takes positive rates for {SENSOR_TOPICS}, got {name}={hz}")
        if not 0 <= self.drop_prob < 1:
            raise ConfigError(f"`drop_prob` must be in [0, 1), got {self.drop_prob}")

    @classmethod
    def clean(cls) -> LogHabits:
        return cls()

    @classmethod
    def robot(cls) -> LogHabits:
        return cls(rates_hz={"joint_states": 400, "imu": 400, "odometry": 200, "contacts": 100},
                   stamp_jitter_s=1e-4, drop_prob=0.01, delay_mean_s=5e-4, delay_min_s=2e-4, action_delay_s=0.003)

    @classmethod
    def arm_robot(cls) -> LogHabits:
        """A real arm's recorder: :meth:`robot`'s jitter, drops and delays at the arm's topic rates."""
        return cls(rates_hz={"joint_states": 500, "ee_pose": 100}, stamp_jitter_s=1e-4, drop_prob=0.01,
                   delay_mean_s=5e-4, delay_min_s=2e-4, action_delay_s=0.003)

    def every(self, stream: str, physics_hz: float) -> int:
        """Publish ``stream`` every this many physics steps."""
        if stream not in self.rates_hz:
            raise ConfigError(f"`rates_hz` has no rate for {stream!r} (it has {sorted(self.rates_hz)}); add one")
        n = physics_hz / self.rates_hz[stream]
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ConfigError(f"{stream} at {self.rates_hz[stream]} Hz does not divide the physics rate "
                              f"{physics_hz:g} Hz; pick a rate that does or change the robot's timestep")
        return round(n)

    def stamps_and_logs(self, t_ns: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(header stamps, log times, kept mask) for true sample times ``t_ns`` (one stream, in order)."""
        n = len(t_ns)
        stamps = t_ns + (rng.normal(0, self.stamp_jitter_s * 1e9, n).astype(np.int64) if self.stamp_jitter_s else 0)
        delay = (rng.exponential(self.delay_mean_s * 1e9, n) if self.delay_mean_s else np.zeros(n)) + self.delay_min_s * 1e9
        keep = rng.random(n) >= self.drop_prob if self.drop_prob else np.ones(n, dtype=bool)
        return stamps, t_ns + delay.astype(np.int64), keep
