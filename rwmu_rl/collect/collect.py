"""Data collection: behaviour policies drive the batched robot, and each env's run is logged like a robot's.

One MCAP file per env holds consecutive episodes between ``/episode`` markers (``start``, then ``end``
on a time-out or ``failure`` on a termination), with a 1 s pause between episodes as a robot's reset
takes. The physics runs at 400 Hz for the real-like log (every sensor sample is a real physics state)
and at 200 Hz for sim. Each frame of a log is the state at a control tick; the action answering it is
published a few ms later, as on a robot. The arm's collection (``task="reach-franka"``) is
:mod:`rwmu_rl.collect.reach`; :func:`collect` runs either. Config, report and budget: :mod:`rwmu_rl.collect.config`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from rwmu_data.profile import load_profile
from rwmu_data.robot_log import RobotLogWriter
from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.collect.config import NS, ActionNoise, CollectConfig, CollectError, CollectReport, EnvLog, StepBudget, act
from rwmu_rl.quat import quat_rotate_inverse
from rwmu_rl.tasks.registry import TASKS
from rwmu_rl.tasks.state import join_features

log = logging.getLogger(__name__)


def collect(config: CollectConfig, out: Path, progress: Callable[[int, int], None] | None = None) -> CollectReport:
    """Run the behaviour policies and write one MCAP log per env under ``out``; ``progress(done, total)`` is called
    every 5% of the budget. The same config writes the same logs: the policies sample their actions from torch's
    global generator (rsl_rl takes none), so it is seeded with ``config.seed`` inside a forked RNG state, which
    leaves the caller's untouched."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        if config.task == "reach-franka":
            from rwmu_rl.collect.reach import collect_reach

            return collect_reach(config, out, progress)
        return _collect_velocity(config, out, progress)


def _collect_velocity(config: CollectConfig, out: Path, progress: Callable[[int, int], None] | None) -> CollectReport:
    """:func:`collect` for the legged robots."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    habits = config.log_habits
    info = TASKS[config.task]
    env = info.resolve("env")(info.resolve("world")(config.domain, num_envs=config.num_envs,
                                                    randomize=config.randomize, seed=config.seed,
                                                    record_substeps=True))
    robot, domain = env.robot.config.robot, env.robot.config.domain
    policies = [load_policy(p) for p in config.policies]
    for p, path in zip(policies, config.policies):
        if p.meta.get("obs_dim") != info.obs_dim or p.meta.get("action_scale") != env.cfg.action_scale:
            raise CollectError(f"{path}: policy for obs {p.meta.get('obs_dim')} / action scale "
                               f"{p.meta.get('action_scale')}, task {config.task} needs {info.obs_dim} / "
                               f"{env.cfg.action_scale}")
    rng = np.random.default_rng(config.seed)
    which = torch.from_numpy(rng.integers(len(policies), size=config.num_envs))
    profile = load_profile(info.profile)
    nj = info.num_actions
    topics = {name: s.topic for name, s in profile.streams.items()}
    contact_names = profile.streams["contacts"].names
    physics_hz = 1.0 / robot.timestep_s
    every = {s: habits.every(s, physics_hz) for s in ("joint_states", "imu", "odometry", "contacts")}
    files = [out / f"{config.domain}_{config.tier}_{i:03d}.mcap" for i in range(config.num_envs)]
    writers = [RobotLogWriter(f) for f in files]
    for i, w in enumerate(writers):
        w.metadata("rwmu.collect", {**config.log_metadata(), "env": i})
    logs = [EnvLog(w, config.t0_ns) for w in writers]
    dt_phys_ns = round(robot.timestep_s * NS)
    dt_ns = dt_phys_ns * robot.decimation
    rep = CollectReport(files=files, transitions=0, episodes=0, failures=0, messages=0, seconds=0.0,
                        trace=[[] for _ in range(config.num_envs)])

    def trace_tick(i: int) -> None:
        if config.trace:
            st = join_features(profile, env.robot.state(noisy=False))["observation.state"][i]
            rep.trace[i].append({"t_ns": logs[i].t_ns, "state": st.double().numpy()})
    t_start = time.perf_counter()

    def start_episode(i: int) -> None:
        lg = logs[i]
        lg.events.append((lg.t_ns - 1_000_000, writers[i].marker, (lg.t_ns - 1_000_000, "start")))
        st = env.robot.state(noisy=False)
        pos, quat = env.robot.base_pos_w[i].double().numpy(), env.robot.base_quat_w[i].double().numpy()
        lin_w = env.robot.base_lin_vel_w[i].double().numpy()
        sample = {"joint_pos": st.joint_pos[i].double().numpy(), "joint_vel": st.joint_vel[i].double().numpy(),
                  "joint_torque": st.joint_torque[i].double().numpy(), "base_pos_w": pos, "base_quat_w": quat,
                  "base_lin_vel_b": quat_rotate_inverse(torch.from_numpy(quat)[None], torch.from_numpy(lin_w)[None])[0].numpy(),
                  "base_ang_vel_b": st.base_ang_vel_b[i].double().numpy(), "contacts": st.contacts[i].double().numpy()}
        for stream in every:
            _sensor(i, stream, np.array([lg.t_ns]), {k: v[None] for k, v in sample.items()})
        feet_tick(i)
        trace_tick(i)

    def feet_tick(i: int) -> None:
        """The humanoid's privileged ``feet`` stream (sole heights, then speeds) once per control tick."""
        if "feet" in topics:
            feet = torch.cat([env.robot.foot_height[i], env.robot.foot_speed[i]]).double().numpy()
            logs[i].events.append((logs[i].t_ns, writers[i].array, (topics["feet"], logs[i].t_ns, feet)))

    noise = domain.noise_std

    def _sensor(i: int, stream: str, t_ns: np.ndarray, s: dict[str, np.ndarray]) -> None:
        w, lg = writers[i], logs[i]
        stamps, logt, keep = habits.stamps_and_logs(t_ns, rng)
        for j in np.flatnonzero(keep):
            st, lt = int(stamps[j]), int(logt[j])
            if stream == "joint_states":
                vel = s["joint_vel"][j] + rng.normal(0, noise.get("joint_vel", 0.0), nj)
                lg.events.append((lt, w.joint_state, (topics[stream], st, lt, profile.joints, s["joint_pos"][j], vel,
                                                      s["joint_torque"][j])))
            elif stream == "imu":
                q = s["base_quat_w"][j]
                ang = s["base_ang_vel_b"][j] + rng.normal(0, noise.get("base_ang_vel_b", 0.0), 3)
                lg.events.append((lt, w.imu, (topics[stream], st, lt, q, ang, (0.0, 0.0, 9.81))))
            elif stream == "odometry":
                q = s["base_quat_w"][j]
                lin = s["base_lin_vel_b"][j] + rng.normal(0, noise.get("base_lin_vel_b", 0.0), 3)
                lg.events.append((lt, w.odometry, (topics[stream], st, lt, s["base_pos_w"][j], q,
                                                   lin, s["base_ang_vel_b"][j])))
            else:
                lg.events.append((lt, w.contacts, (topics[stream], st, lt, contact_names, s["contacts"][j] > 0.5)))

    for i in range(config.num_envs):
        start_episode(i)
    global_sub = np.zeros(config.num_envs, dtype=np.int64)  # physics steps since the episode start
    budget = StepBudget(config, progress)
    perturb = ActionNoise(config, nj)
    while not budget.met:
        obs = env.get_observations()["policy"]
        actions = torch.zeros(config.num_envs, nj)
        for k, pol in enumerate(policies):
            m = which == k
            if m.any():
                actions[m] = act(pol, obs[m], config.deterministic)
        actions = perturb(actions)
        targets = env.joint_targets(actions.clamp(-10.0, 10.0)).double().numpy()
        command = env.command.double().numpy()
        for i, lg in enumerate(logs):
            t = lg.t_ns
            lg.events.append((t, writers[i].twist, (topics["command"], t, t, (command[i, 0], command[i, 1], 0.0),
                                                     (0.0, 0.0, command[i, 2]))))
            ta = t + round(habits.action_delay_s * NS)
            lg.events.append((ta, writers[i].array, (topics["action"], ta, targets[i])))
        _, reward, dones, _ = env.step(actions)
        if config.trace:
            for i in range(config.num_envs):
                rep.trace[i][-1]["reward"] = float(reward[i])
                rep.trace[i][-1]["terms"] = {k: float(v[i]) for k, v in env.last_terms.items()}
        subs = env.last_substeps
        dec = robot.decimation
        n = config.num_envs
        quat = torch.from_numpy(subs["base_quat_w"].reshape(-1, 4))
        lin_b = quat_rotate_inverse(quat, torch.from_numpy(subs["base_lin_vel_w"].reshape(-1, 3)))
        subs["base_lin_vel_b"] = lin_b.numpy().reshape(n, dec, 3)
        for i, lg in enumerate(logs):
            sub_t = lg.t_ns + dt_phys_ns * np.arange(1, dec + 1)
            index = global_sub[i] + np.arange(1, dec + 1)
            for stream, k in every.items():
                sel = np.flatnonzero(index % k == 0)
                if stream == "contacts" and len(sel):  # a contact message says "touched since the last one"
                    c = subs["contacts"][i]
                    window = np.stack([c[max(0, j - k + 1):j + 1].max(axis=0) for j in sel])
                    _sensor(i, stream, sub_t[sel], {"contacts": window})
                elif len(sel):
                    _sensor(i, stream, sub_t[sel], {key: v[i][sel] for key, v in subs.items()})
            lg.t_ns += dt_ns
            global_sub[i] += dec
            if not dones[i]:
                feet_tick(i)
                trace_tick(i)
        budget.step(dones)
        finished = dones.nonzero().squeeze(-1).tolist()
        for i in finished:
            lg = logs[i]
            failed = bool(env.last_terminated[i])
            lg.events.append((lg.t_ns + 1_000_000, writers[i].marker, (lg.t_ns + 1_000_000, "failure" if failed else "end")))
            rep.messages += lg.flush()
            rep.episodes += 1
            rep.failures += failed
            lg.t_ns += NS  # the robot is reset: one second without data
            global_sub[i] = 0
            which[i] = int(rng.integers(len(policies)))
            perturb.reset(i)
            start_episode(i)
    for i, lg in enumerate(logs):  # episodes still running end as time-outs
        lg.events.append((lg.t_ns + 1_000_000, writers[i].marker, (lg.t_ns + 1_000_000, "end")))
        rep.messages += lg.flush()
        rep.episodes += 1
        writers[i].close()
    rep.transitions, rep.seconds = budget.counted, time.perf_counter() - t_start
    return rep


__all__ = ["CollectConfig", "CollectError", "CollectReport", "collect"]
