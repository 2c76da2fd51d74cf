"""One batched legged env's episodes logged like a robot's: :class:`EpisodeRecorder`.

Attach it to any :class:`~rwmu_rl.envs.velocity_env.VelocityEnv` built with ``record_substeps=True`` and call
:meth:`~EpisodeRecorder.before_step` and :meth:`~EpisodeRecorder.after_step` around each ``env.step``: each
recorded env gets one MCAP file of consecutive episodes between ``/episode`` markers (``start``, then ``end`` on a
time-out or ``failure`` on a termination) with a 1 s pause between episodes, as a robot's reset takes. Sensor
streams (``/joint_states``, ``/imu``, ``/odometry``, ``/contacts``) are published on physics substeps at the
rates of the :class:`~rwmu_rl.collect.habits.LogHabits`, with their jitter, drops and delays; the command and the
joint targets once per control tick, the targets ``action_delay_s`` after the frame they answer. Collection
(:mod:`rwmu_rl.collect.collect`) and the training history (:mod:`rwmu_rl.collect.history`) both log through it,
so their logs ingest with the same profile.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from rwmu_data.profile import Profile
from rwmu_data.robot_log import RobotLogWriter
from rwmu_rl.collect.config import NS, EnvLog
from rwmu_rl.collect.habits import LogHabits
from rwmu_rl.quat import quat_rotate_inverse
from rwmu_rl.tasks.state import join_features

SENSOR_STREAMS = ("joint_states", "imu", "odometry", "contacts")
"""The legged robots' sensor streams, published on physics substeps."""
MARKER_OFFSET_NS = 1_000_000
"""An episode's ``start`` marker comes 1 ms before its first frame, its ``end`` / ``failure`` 1 ms after its last."""
RESET_PAUSE_NS = NS
"""The robot is reset between episodes: one second without data."""


class EpisodeRecorder:
    """Logs the episodes of envs ``env_ids`` of a batched legged env, one MCAP file each.

    Every random draw of the log (stamp jitter, drops, delays, sensor noise) comes from ``rng``, in a fixed order,
    so the same run writes the same bytes.

    Args:
        env: a :class:`~rwmu_rl.envs.velocity_env.VelocityEnv` whose robot records substeps (``record_substeps``).
        profile: the task's robot profile (topics, joint and contact names).
        habits: rates, jitter, drops and delays of the log.
        files: one ``.mcap`` path per recorded env (their folder must exist).
        env_ids: which env each file records (len(files),); the episodes in progress start at construction.
        t0_ns: the log time of the first frame, one for all or one per recorded env.
        rng: the generator of the log's random draws.
        noise_std: sensor noise (std per state field, ``joint_vel``, ``base_ang_vel_b``, ``base_lin_vel_b``) added
            to the logged values; ``{}``: the true states.
        metadata: ``(name, record)`` written first into every file, with ``env`` (the env id) added.
        trace: keep the simulator's true state and reward at every control tick (:attr:`trace`, for tests).

    Raises:
        ConfigError: a habit's rate does not divide the physics rate.
    """

    def __init__(self, env, *, profile: Profile, habits: LogHabits, files: Sequence[Path], env_ids: Sequence[int],
                 t0_ns: int | Sequence[int], rng: np.random.Generator, noise_std: dict[str, float] | None = None,
                 metadata: tuple[str, dict] | None = None, trace: bool = False):
        if len(files) != len(env_ids):
            raise ValueError(f"one file per recorded env: {len(files)} files for {len(env_ids)} env ids")
        self.env, self.profile, self.habits, self.rng = env, profile, habits, rng
        self.noise = dict(noise_std or {})
        self.env_ids = [int(i) for i in env_ids]
        self._ids = torch.tensor(self.env_ids, dtype=torch.long)
        robot = env.robot.config.robot
        self.nj = env.num_actions
        self.topics = {name: s.topic for name, s in profile.streams.items()}
        self.contact_names = profile.streams["contacts"].names
        physics_hz = 1.0 / robot.timestep_s
        self.every = {s: habits.every(s, physics_hz) for s in SENSOR_STREAMS}
        self.decimation = robot.decimation
        self.dt_phys_ns = round(robot.timestep_s * NS)
        self.dt_ns = self.dt_phys_ns * robot.decimation
        self.files = [Path(f) for f in files]
        self.writers = [RobotLogWriter(f) for f in self.files]
        if metadata is not None:
            name, record = metadata
            for w, i in zip(self.writers, self.env_ids):
                w.metadata(name, {**record, "env": i})
        starts = [t0_ns] * len(files) if isinstance(t0_ns, int) else [int(t) for t in t0_ns]
        self.logs = [EnvLog(w, t) for w, t in zip(self.writers, starts)]
        self.trace: list[list[dict]] | None = [[] for _ in self.env_ids] if trace else None
        self.messages = self.episodes = self.failures = 0
        self._sub = np.zeros(len(files), dtype=np.int64)  # physics steps since each episode's start
        self._closed = False
        for k in range(len(files)):
            self._start_episode(k)

    @property
    def t_ns(self) -> list[int]:
        """Each recorded env's log time now: the next frame's, or after :meth:`close` where a next file would
        start (past the reset pause)."""
        return [lg.t_ns for lg in self.logs]

    def before_step(self, actions: torch.Tensor) -> None:
        """Log this tick's command and the joint targets answering it; call just before ``env.step(actions)``.

        Args:
            actions: the policy's actions (num_envs, num_actions), policy units, as ``env.step`` gets them.
        """
        env, ids = self.env, self._ids
        targets = env.joint_targets(actions.detach()[ids.to(actions.device)].clamp(-10.0, 10.0)).double().cpu().numpy()
        command = env.command[ids.to(env.command.device)].double().cpu().numpy()
        delay_ns = round(self.habits.action_delay_s * NS)
        for k, lg in enumerate(self.logs):
            t, w = lg.t_ns, self.writers[k]
            lg.events.append((t, w.twist, (self.topics["command"], t, t, (command[k, 0], command[k, 1], 0.0),
                                           (0.0, 0.0, command[k, 2]))))
            lg.events.append((t + delay_ns, w.array, (self.topics["action"], t + delay_ns, targets[k])))

    def after_step(self, dones: torch.Tensor, rewards: torch.Tensor | None = None,
                   on_reset: Callable[[int], None] | None = None) -> None:
        """Log the step ``env.step`` just took: its physics substeps, then the end of every recorded episode it
        finished (``failure`` where ``env.last_terminated``, else ``end``) and the start of the next.

        Args:
            dones: (num_envs,) bool, ``env.step``'s.
            rewards: (num_envs,) ``env.step``'s rewards, kept in :attr:`trace` with ``env.last_terms``.
            on_reset: called with the position of each recorded env whose episode ended, between its end and the
                next episode's first sample (a collector draws the next episode's policy there).
        """
        env, ids = self.env, self._ids
        done = dones.detach().cpu()[ids].numpy().astype(bool)
        if self.trace is not None and rewards is not None:
            reward = rewards.detach().cpu()[ids]
            terms = {name: v.detach().cpu()[ids] for name, v in env.last_terms.items()}
            for k in range(len(self.logs)):
                self.trace[k][-1]["reward"] = float(reward[k])
                self.trace[k][-1]["terms"] = {name: float(v[k]) for name, v in terms.items()}
        subs = {name: v[self.env_ids] for name, v in env.last_substeps.items()}
        dec, n = self.decimation, len(self.logs)
        quat = torch.from_numpy(subs["base_quat_w"].reshape(-1, 4))
        lin_b = quat_rotate_inverse(quat, torch.from_numpy(subs["base_lin_vel_w"].reshape(-1, 3)))
        subs["base_lin_vel_b"] = lin_b.numpy().reshape(n, dec, 3)
        for k, lg in enumerate(self.logs):
            sub_t = lg.t_ns + self.dt_phys_ns * np.arange(1, dec + 1)
            index = self._sub[k] + np.arange(1, dec + 1)
            for stream, every in self.every.items():
                sel = np.flatnonzero(index % every == 0)
                if stream == "contacts" and len(sel):  # a contact message says "touched since the last one"
                    c = subs["contacts"][k]
                    window = np.stack([c[max(0, j - every + 1):j + 1].max(axis=0) for j in sel])
                    self._sensor(k, stream, sub_t[sel], {"contacts": window})
                elif len(sel):
                    self._sensor(k, stream, sub_t[sel], {name: v[k][sel] for name, v in subs.items()})
            lg.t_ns += self.dt_ns
            self._sub[k] += dec
            if not done[k]:
                self._feet_tick(k)
                self._trace_tick(k)
        if not done.any():
            return
        terminated = env.last_terminated.detach().cpu()[ids].numpy().astype(bool)
        for k in np.flatnonzero(done).tolist():
            self._end_episode(k, "failure" if terminated[k] else "end")
            self.failures += bool(terminated[k])
            self._sub[k] = 0
            if on_reset is not None:
                on_reset(k)
            self._start_episode(k)

    def close(self) -> None:
        """End the episodes still running as time-outs (``end``), write them and close the files."""
        if self._closed:
            return
        for k in range(len(self.logs)):
            self._end_episode(k, "end")
            self.writers[k].close()
        self._closed = True

    def _end_episode(self, k: int, marker: str) -> None:
        lg = self.logs[k]
        t = lg.t_ns + MARKER_OFFSET_NS
        lg.events.append((t, self.writers[k].marker, (t, marker)))
        self.messages += lg.flush()
        self.episodes += 1
        lg.t_ns += RESET_PAUSE_NS

    def _start_episode(self, k: int) -> None:
        """The ``start`` marker and the first sample of every stream: the env's state now (just reset, or where a
        recording begins)."""
        env, i, lg = self.env, self.env_ids[k], self.logs[k]
        t = lg.t_ns - MARKER_OFFSET_NS
        lg.events.append((t, self.writers[k].marker, (t, "start")))
        st = env.robot.state(noisy=False)
        pos, quat = env.robot.base_pos_w[i].double().cpu().numpy(), env.robot.base_quat_w[i].double().cpu().numpy()
        lin_w = env.robot.base_lin_vel_w[i].double().cpu().numpy()
        lin_b = quat_rotate_inverse(torch.from_numpy(quat)[None], torch.from_numpy(lin_w)[None])[0].numpy()
        sample = {"joint_pos": st.joint_pos[i], "joint_vel": st.joint_vel[i], "joint_torque": st.joint_torque[i],
                  "base_ang_vel_b": st.base_ang_vel_b[i], "contacts": st.contacts[i]}
        sample = {name: v.double().cpu().numpy() for name, v in sample.items()}
        sample |= {"base_pos_w": pos, "base_quat_w": quat, "base_lin_vel_b": lin_b}
        for stream in self.every:
            self._sensor(k, stream, np.array([lg.t_ns]), {name: v[None] for name, v in sample.items()})
        self._feet_tick(k)
        self._trace_tick(k)

    def _feet_tick(self, k: int) -> None:
        """The humanoid's privileged ``feet`` stream (sole heights, then speeds) once per control tick."""
        if "feet" in self.topics:
            i, lg = self.env_ids[k], self.logs[k]
            feet = torch.cat([self.env.robot.foot_height[i], self.env.robot.foot_speed[i]]).double().cpu().numpy()
            lg.events.append((lg.t_ns, self.writers[k].array, (self.topics["feet"], lg.t_ns, feet)))

    def _trace_tick(self, k: int) -> None:
        if self.trace is not None:
            st = join_features(self.profile, self.env.robot.state(noisy=False))["observation.state"][self.env_ids[k]]
            self.trace[k].append({"t_ns": self.logs[k].t_ns, "state": st.double().cpu().numpy()})

    def _sensor(self, k: int, stream: str, t_ns: np.ndarray, s: dict[str, np.ndarray]) -> None:
        """Samples of one sensor stream at true times ``t_ns``, through the habits (stamps, drops, delays)."""
        w, lg, rng, noise, topic = self.writers[k], self.logs[k], self.rng, self.noise, self.topics[stream]
        stamps, logt, keep = self.habits.stamps_and_logs(t_ns, rng)
        for j in np.flatnonzero(keep):
            st, lt = int(stamps[j]), int(logt[j])
            if stream == "joint_states":
                vel = s["joint_vel"][j] + rng.normal(0, noise.get("joint_vel", 0.0), self.nj)
                lg.events.append((lt, w.joint_state, (topic, st, lt, self.profile.joints, s["joint_pos"][j], vel,
                                                      s["joint_torque"][j])))
            elif stream == "imu":
                q = s["base_quat_w"][j]
                ang = s["base_ang_vel_b"][j] + rng.normal(0, noise.get("base_ang_vel_b", 0.0), 3)
                lg.events.append((lt, w.imu, (topic, st, lt, q, ang, (0.0, 0.0, 9.81))))
            elif stream == "odometry":
                q = s["base_quat_w"][j]
                lin = s["base_lin_vel_b"][j] + rng.normal(0, noise.get("base_lin_vel_b", 0.0), 3)
                lg.events.append((lt, w.odometry, (topic, st, lt, s["base_pos_w"][j], q, lin, s["base_ang_vel_b"][j])))
            else:
                lg.events.append((lt, w.contacts, (topic, st, lt, self.contact_names, s["contacts"][j] > 0.5)))


__all__ = ["MARKER_OFFSET_NS", "RESET_PAUSE_NS", "SENSOR_STREAMS", "EpisodeRecorder"]
