"""``rwmu-viz``: each command's saved recording read back with rerun's own reader (no display needed)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import rerun as rr
import torch

import rwmu_viz as vl
from cli import viz
from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, Episode, read_frames
from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import load_world_model, save_checkpoint
from rwmu_models.config import WorldModelConfig
from rwmu_models.model import WorldModel, normalization_stats
from rwmu_rl.behaviour.policy import PPOConfig, build_actor, save_policy
from rwmu_rl.robots.arm import ArmModel
from rwmu_rl.robots.humanoid import HumanoidModel
from rwmu_rl.robots.quadruped import DEFAULT_JOINT_POS

M, FRAMES = 6, 30
SYNC = {"grid_frames": 31, "match_rate": 0.9677,
        "staleness_ms": {"imu": {"p50": 1.25, "p95": 2.5, "max": 3.0}, "joint_states": {"p50": 0.5, "p95": 1.0,
                                                                                       "max": 1.5}}}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _episode(n: int, rng: np.random.Generator, first: int) -> Episode:
    """A standing, slightly tilted ANYmal log: gravity near (0, 0, -1), joints near the default pose."""
    q0 = np.asarray(DEFAULT_JOINT_POS, dtype=np.float32)
    state = np.zeros((n, 45), dtype=np.float32)
    state[:, 0:6] = 0.2 * rng.normal(size=(n, 6))
    g = np.array([0.1, -0.05, -1.0]) + 0.02 * rng.normal(size=(n, 3))
    state[:, 6:9] = g / np.linalg.norm(g, axis=1, keepdims=True)
    state[:, 9:21] = q0 + 0.1 * rng.normal(size=(n, 12))
    state[:, 21:33] = 0.5 * rng.normal(size=(n, 12))
    state[:, 33:45] = 10.0 * rng.normal(size=(n, 12))
    privileged = np.zeros((n, 8), dtype=np.float32)
    privileged[:, 4:] = rng.random((n, 4)) < 0.7
    data = {"observation.state": state, "observation.privileged": privileged,
            "observation.command": rng.uniform(-1, 1, (n, 3)).astype(np.float32),
            "action": (q0 + 0.1 * rng.normal(size=(n, 12))).astype(np.float32), DONE_KEY: np.zeros(n, dtype=bool)}
    return Episode(data=data, meta={"domain": "real", "source": {"file": f"ep{first}.mcap", "sha256": "0" * 64},
                                    "sync": SYNC})


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A 2-episode anymal_d dataset, an untrained normalized RWM-U (B = 3) and an untrained policy."""
    root = tmp_path_factory.mktemp("viz")
    catalog = Catalog(root / "catalog")
    rng = np.random.default_rng(0)
    ref = catalog.create("tiny", load_profile("anymal_d"), [_episode(FRAMES, rng, i * FRAMES) for i in range(2)],
                         {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
    frames = read_frames(catalog.path(ref))
    torch.manual_seed(0)
    config = WorldModelConfig(state_dim=45, action_dim=12, privileged_dim=8, ensemble_size=3, gru_hidden=16,
                              gru_layers=1, head_hidden=(16,))
    model = WorldModel(config)
    model.set_normalization(normalization_stats(frames.columns))
    wm = root / "wm.pt"
    save_checkpoint(wm, {"model_config": config.to_dict(), "model": model.state_dict(),
                         "lineage": {"dataset": str(ref), "content_hash": catalog.lineage(ref)["content_hash"]}})
    ppo = PPOConfig(hidden_dims=(8,))
    policy = root / "policy.pt"
    save_policy(policy, build_actor(48, 12, ppo), {"task": "anymal-velocity", "obs_dim": 48, "num_actions": 12,
                                              "ppo": {**ppo.__dict__, "hidden_dims": [8]}})
    return {"root": root, "catalog": catalog, "ref": str(ref), "frames": frames, "wm": wm, "policy": policy}


def read_recording(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Entity path -> column -> values, rows sorted by the entity's timeline (static columns as logged)."""
    chunks: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        chunks.setdefault(chunk.entity_path, []).append(chunk.to_record_batch().to_pydict())
    out = {}
    for entity, parts in chunks.items():
        cols: dict[str, list] = {}
        for part in parts:
            for name, values in part.items():
                if name != "rerun.controls.RowId":
                    cols.setdefault(name, []).extend(values)
        index = next((k for k in ("frame", "step") if k in cols), None)
        order = np.argsort(cols[index], kind="stable") if index else None
        out[entity] = {k: [v[i] for i in order] if order is not None and len(v) == len(order) else v
                       for k, v in cols.items()}
    return out


def scalars(rec: dict, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(timeline values, (T, K) scalars) of a time-series entity."""
    cols = rec[entity]
    index = "frame" if "frame" in cols else "step"
    return np.asarray(cols[index]), np.asarray(cols["Scalars:scalars"], dtype=np.float64)


def names(rec: dict, entity: str) -> list[str]:
    return list(rec[entity]["SeriesLines:names"][0])


def blueprint_views(path: Path) -> set[tuple[str, str]]:
    """(view class, origin) of every view in the recording's default blueprint."""
    reader = rr.chunk.RrdReader(path)
    (store,) = reader.blueprints()
    views = set()
    for chunk in reader.stream(store=store):
        cols = chunk.to_record_batch().to_pydict()
        if "ViewBlueprint:class_identifier" in cols:
            views.add((cols["ViewBlueprint:class_identifier"][0][0], cols["ViewBlueprint:space_origin"][0][0]))
    return views


def test_help_lists_the_three_commands(capsys):
    with pytest.raises(SystemExit) as e:
        viz.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert all(cmd in out for cmd in ("dataset", "rollout", "imagine"))
    for cmd in ("dataset", "rollout", "imagine"):
        with pytest.raises(SystemExit):
            viz.main([cmd, "--help"])
        assert "--save" in capsys.readouterr().out


def test_dataset_recording_has_named_feature_groups_sync_report_and_robot(world, tmp_path):
    out = tmp_path / "ds.rrd"
    assert viz.main(["dataset", world["ref"], "--episode", "1", "--catalog", str(world["catalog"].root),
                     "--save", str(out)]) == 0
    rec = read_recording(out)
    profile = load_profile("anymal_d")
    episode = world["frames"].episode(1)
    expected = {"/state/base_lin_vel": (0, 3), "/state/base_ang_vel": (3, 6), "/state/gravity": (6, 9),
                "/state/joint_pos": (9, 21), "/state/joint_vel": (21, 33), "/state/joint_torque": (33, 45)}
    for entity, (lo, hi) in expected.items():
        frames, values = scalars(rec, entity)
        np.testing.assert_array_equal(frames, np.arange(FRAMES))
        np.testing.assert_allclose(values, episode.data["observation.state"][:, lo:hi], rtol=1e-6)
        assert names(rec, entity) == profile.features["observation.state"].names[lo:hi]
    for entity, key in (("/privileged/contact", "observation.privileged"), ("/command/cmd", "observation.command"),
                        ("/action/joint_pos_target", "action")):
        np.testing.assert_allclose(scalars(rec, entity)[1], episode.data[key], rtol=1e-6)
        assert names(rec, entity) == profile.features[key].names
    # Command over measured velocity, and the gait diagram: contact channel i as lane i, 0.8 high in contact.
    _, vx = scalars(rec, "/tracking/base_lin_vel_x_b")
    expected_vx = np.stack([episode.data["observation.command"][:, 0], episode.data["observation.state"][:, 0]], 1)
    np.testing.assert_allclose(vx, expected_vx, rtol=1e-6)
    _, lanes = scalars(rec, "/gait")
    np.testing.assert_allclose(lanes, np.arange(8) + 0.8 * episode.data["observation.privileged"], rtol=1e-6)
    np.testing.assert_allclose(rec["/state/joint_pos"]["time"][3].total_seconds(), 3 / 50)  # duration timeline
    sync = rec["/sync"]["TextDocument:text"][0][0]
    assert "0.9677" in sync and "| imu | 1.25 | 2.5 | 3.0 |" in sync
    # The robot: one entity per geom, posed over time; the base at standing height with zero yaw.
    geoms = {e.removeprefix("/robot/") for e in rec if e.startswith("/robot/")}
    assert {"base", "LF_THIGH", "RH_SHANK", "LH_FOOT"} <= geoms and len(geoms) == 17
    base = rec["/robot/base"]
    assert np.asarray(base["frame"]).tolist() == list(range(FRAMES))
    np.testing.assert_allclose(np.asarray(base["Transform3D:translation"])[:, 0], [[0, 0, 0.585]] * FRAMES,
                               atol=1e-6)
    assert rec["/robot/LF_THIGH"]["Capsules3D:radii"][0] == [pytest.approx(0.04)]
    views = blueprint_views(out)
    assert {("3D", "robot"), ("TextDocument", "sync"), ("TimeSeries", "state/joint_pos"),
            ("TimeSeries", "action/joint_pos_target")} <= views


def test_base_orientation_reproduces_the_logged_gravity_with_zero_yaw():
    rng = np.random.default_rng(1)
    g = np.array([0.0, 0.0, -1.0]) + 0.4 * rng.normal(size=(20, 3))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    quat = vl.base_quat_from_gravity(g)
    for q, gb in zip(quat, g, strict=True):
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, np.roll(q, 1))  # x, y, z, w -> MuJoCo w, x, y, z
        rot = mat.reshape(3, 3)
        np.testing.assert_allclose(rot.T @ [0, 0, -1], gb, atol=1e-9)  # projected gravity, body frame
        assert abs(rot[1, 0]) < 1e-9 and rot[0, 0] > 0  # the base's x axis heads along world x: no yaw


def test_rollout_recording_shows_the_models_prediction_heads_and_uncertainty(world, tmp_path):
    out = tmp_path / "roll.rrd"
    start, horizon = 2, 15
    assert viz.main(["rollout", "--world-model", str(world["wm"]), "--dataset", world["ref"], "--episode", "0",
                     "--start", str(start), "--history", str(M), "--horizon", str(horizon),
                     "--catalog", str(world["catalog"].root), "--save", str(out)]) == 0
    rec = read_recording(out)
    model, _ = load_world_model(world["wm"])
    ep = world["frames"].episode(0)
    s = torch.from_numpy(ep.data["observation.state"][start:start + M + horizon])[None]
    a = torch.from_numpy(ep.data["action"][start:start + M + horizon])[None]
    expected = model.rollout(s[:, :M], a[:, :M], a[:, M:M + horizon - 1])
    base = "/rollout/joint_pos/joint_pos.LF_KFE"  # state dim 11
    frames, pred = scalars(rec, f"{base}/prediction")
    np.testing.assert_array_equal(frames, start + M + np.arange(horizon))
    np.testing.assert_allclose(pred[:, 0], expected["state"][0, :, 11].numpy(), rtol=1e-6, atol=1e-6)
    truth_frames, truth = scalars(rec, f"{base}/truth")
    np.testing.assert_array_equal(truth_frames, start + np.arange(M + horizon))
    np.testing.assert_allclose(truth[:, 0], s[0, :, 11].numpy(), rtol=1e-6)
    heads = scalars(rec, f"{base}/heads")[1]
    assert heads.shape == (horizon, 3) and names(rec, f"{base}/heads") == ["head 0", "head 1", "head 2"]
    np.testing.assert_allclose(heads, expected["head_states"][:, 0, :, 11].numpy().T, rtol=1e-5, atol=1e-6)
    spread = scalars(rec, f"{base}/spread")[1]
    np.testing.assert_allclose(spread.mean(1), heads.mean(1), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(scalars(rec, "/uncertainty/epistemic")[1][:, 0], expected["epistemic"][0].numpy(),
                               rtol=1e-5)
    alea = scalars(rec, f"{base}/aleatoric")[1]
    np.testing.assert_allclose((alea[:, 1] - alea[:, 0]) / 2, expected["aleatoric_std"][0, :, 11].numpy(), rtol=1e-4)
    err = scalars(rec, "/error")[1]
    assert names(rec, "/error")[-1] == "all" and err.shape == (horizon, 7) and (err >= 0).all()
    assert {"/contacts/prediction", "/contacts/truth", "/termination", "/uncertainty/aleatoric"} <= set(rec)
    assert len([e for e in rec if e.startswith("/rollout/")]) == 45 * 5
    # The ghost: the predicted robot, 1 m to the side, posed on the predicted frames only.
    assert rec["/robot/predicted"]["Transform3D:translation"] == [[[0.0, 1.0, 0.0]]]
    assert np.asarray(rec["/robot/predicted/base"]["frame"]).tolist() == frames.tolist()
    assert np.asarray(rec["/robot/truth/base"]["frame"]).tolist() == truth_frames.tolist()
    views = blueprint_views(out)
    assert {("3D", "robot"), ("TimeSeries", "error"), ("TimeSeries", base.lstrip("/"))} <= views


def test_imagine_recording_logs_each_episodes_terms_penalty_and_uncertainty(world, tmp_path):
    out = tmp_path / "imagine.rrd"
    steps = 8
    assert viz.main(["imagine", "--policy", str(world["policy"]), "--world-model", str(world["wm"]),
                     "--episodes", "2", "--steps", str(steps), "--history", str(M), "--lambda", "2.0",
                     "--catalog", str(world["catalog"].root), "--save", str(out)]) == 0
    rec = read_recording(out)
    for e in range(2):
        root = f"/episode_{e}"
        n = len(scalars(rec, f"{root}/uncertainty/epistemic")[0])
        assert 1 <= n <= steps
        step_index, joint_pos = scalars(rec, f"{root}/state/joint_pos")
        np.testing.assert_array_equal(step_index, np.arange(n))
        assert joint_pos.shape == (n, 12) and scalars(rec, f"{root}/action")[1].shape == (n, 12)
        assert scalars(rec, f"{root}/command")[1].shape == (n, 3)
        for term in ("track_lin_vel_xy", "feet_air_time", "total"):
            assert len(scalars(rec, f"{root}/reward/{term}")[1]) == n
        epistemic = scalars(rec, f"{root}/uncertainty/epistemic")[1][:, 0]
        penalty = scalars(rec, f"{root}/reward/uncertainty_penalty")[1][:, 0]
        np.testing.assert_allclose(-penalty, 2.0 * 0.02 * epistemic, rtol=1e-5)  # lambda * dt * u
        assert f"{root}/robot/base" in rec
    views = blueprint_views(out)
    assert "/info" in rec and {("3D", "/"), ("TimeSeries", "episode_1/reward")} <= views


def test_user_errors_are_one_line(world, tmp_path, capsys):
    args = ["--catalog", str(world["catalog"].root), "--save", str(tmp_path / "x.rrd")]
    assert viz.main(["dataset", world["ref"], "--episode", "7", *args]) == 2
    assert "has 2 episode(s)" in capsys.readouterr().err
    assert viz.main(["rollout", "--world-model", str(world["wm"]), "--dataset", world["ref"], "--start", "28",
                     "--history", str(M), *args]) == 2
    assert "lower --start or --history" in capsys.readouterr().err


def test_served_recordings_listen_on_localhost_only():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    rec, url = vl.open_recording("test", port=port)
    try:
        assert url == f"rerun+http://127.0.0.1:{port}/proxy"
        socket.create_connection(("127.0.0.1", port), timeout=5).close()
    finally:
        rec.disconnect()


def test_rerun_is_imported_only_by_the_viewer():
    code = ("import sys, rwmu_data.catalog, rwmu_data.dataset, rwmu_models.checkpoint, rwmu_rl.imagination, cli.viz;"
            "viz = cli.viz.build_parser(); assert 'rerun' not in sys.modules, 'rerun imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])


def test_without_a_display_the_viewer_is_refused_before_any_work(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    code = viz.main(["dataset", "missing@v1", "--catalog", str(tmp_path)])  # the dataset is never looked up
    err = capsys.readouterr().err
    assert code == 2 and "no display" in err and "--save FILE.rrd" in err and "--serve" in err


def test_eval_policy_rrd_records_true_episodes_with_base_pose_tracking_and_falls(tmp_path, capsys):
    from cli import eval as eval_cli

    out, score = tmp_path / "eval.rrd", tmp_path / "score.json"
    assert eval_cli.main(["policy", "--policy", "random:1.0", "--domain", "real", "--episodes", "3",
                          "--rrd", str(out), "--rrd-episodes", "2", "--out", str(score)]) == 0
    assert "saved" in capsys.readouterr().out
    rec = read_recording(out)
    result = json.loads(score.read_text())
    for e in range(2):
        steps, vx = scalars(rec, f"/episode_{e}/tracking/forward_velocity")
        assert names(rec, f"/episode_{e}/tracking/forward_velocity") == ["command", "measured"]
        assert vx.shape == (len(steps), 2) and steps.tolist() == list(range(len(steps)))
        _, total = scalars(rec, f"/episode_{e}/reward/total")
        assert len(total) == len(steps)
        base = np.asarray(rec[f"/episode_{e}/robot/base"]["Transform3D:translation"])[:, 0]
        assert len(base) == len(steps) and abs(base[0, 2] - 0.585) < 0.1  # MuJoCo's base, starting near standing
    info = rec["/info"]["TextDocument:text"][0][0]
    assert ("fell" in info) == (result["failure_rate"] > 0)
    assert {("3D", "/"), ("TimeSeries", "episode_0/tracking/forward_velocity")} <= blueprint_views(out)


def _robot_episode(profile: str, joint_pos: np.ndarray, joints_at: int, gravity: np.ndarray | None,
                   gravity_at: int | None) -> Episode:
    """A synthetic episode of ``profile``: zeros but for the joint positions (T, J), gravity (T, 3) and unit
    quaternions (an all-zero quaternion is no orientation)."""
    n = len(joint_pos)
    data = {key: np.zeros((n, f.dim), dtype=np.float32) for key, f in load_profile(profile).features.items()}
    data[DONE_KEY] = np.zeros(n, dtype=bool)
    state = data["observation.state"]
    state[:, joints_at:joints_at + joint_pos.shape[1]] = joint_pos
    if gravity is not None:
        state[:, gravity_at:gravity_at + 3] = gravity
    if profile == "franka_reach":  # ee_quat and target_quat (x, y, z, w): the tool-down (1, 0, 0, 0)
        state[:, 17] = data["observation.command"][:, 3] = 1.0
    return Episode(data=data, meta={"domain": "real"})


# Offsets into observation.state, from the profiles' TOML: unitree_g1 is base_lin_vel 3, base_ang_vel 3,
# gravity 3, joint_pos 29, ...; franka_reach is joint_pos 7, joint_vel 7, ee_pos 3, ee_quat 4 (no gravity).
@pytest.mark.parametrize(("profile", "model", "joints_at", "gravity_at", "geom", "n_geoms"), [
    ("unitree_g1", HumanoidModel, 9, 6, "left_hand", 31),
    ("franka_reach", ArmModel, 0, None, "hand", 9),
])
def test_dataset_draws_the_humanoid_and_the_arm_as_mujoco_poses_them(tmp_path, profile, model, joints_at,
                                                                     gravity_at, geom, n_geoms):
    n = 5
    robot = model().compile()
    rng = np.random.default_rng(2)
    joint_pos = robot.default_qpos[robot.qpos_adr] + 0.3 * rng.normal(size=(n, len(robot.qpos_adr)))
    joint_pos = joint_pos.astype(np.float32)
    pitch = np.linspace(-0.2, 0.3, n)
    # A pure pitch p about y: R^T (0, 0, -1) = (sin p, 0, -cos p), quaternion (cos p/2, 0, sin p/2, 0).
    gravity = np.stack([np.sin(pitch), 0 * pitch, -np.cos(pitch)], 1).astype(np.float32)
    catalog = Catalog(tmp_path / "catalog")
    episode = _robot_episode(profile, joint_pos, joints_at, gravity if gravity_at is not None else None, gravity_at)
    ref = catalog.create("tiny", load_profile(profile), [episode],
                         {"kind": "ingest", "sources": [], "parameters": {}, "seed": None})
    out = tmp_path / "robot.rrd"
    assert viz.main(["dataset", str(ref), "--catalog", str(catalog.root), "--save", str(out)]) == 0
    rec = read_recording(out)
    geoms = {e for e in rec if e.startswith("/robot/")}
    assert len(geoms) == n_geoms and f"/robot/{geom}" in geoms
    assert all("Transform3D:translation" in rec[e] for e in geoms)
    assert ("3D", "robot") in blueprint_views(out)
    # MuJoCo's own kinematics of the same angles: a free base level at 0.757 m then pitched; the arm's fixed.
    m, d, g = robot.model, mujoco.MjData(robot.model), robot.model.geom(geom).id
    pos, quat = (np.asarray(rec[f"/robot/{geom}"][f"Transform3D:{c}"])[:, 0] for c in ("translation", "quaternion"))
    for t in range(n):
        d.qpos[:] = robot.default_qpos
        if gravity_at is not None:
            d.qpos[robot.root_qpos_adr:robot.root_qpos_adr + 7] = [0, 0, 0.757, np.cos(pitch[t] / 2), 0,
                                                                   np.sin(pitch[t] / 2), 0]
        d.qpos[robot.qpos_adr] = joint_pos[t]
        mujoco.mj_kinematics(m, d)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, np.roll(np.asarray(quat[t], dtype=np.float64), 1))  # x, y, z, w -> w, x, y, z
        np.testing.assert_allclose(pos[t], d.geom_xpos[g], atol=1e-5)
        np.testing.assert_allclose(mat, d.geom_xmat[g], atol=1e-5)
    assert np.ptp(pos, axis=0).max() > 0.05  # the geom moves with the joints: not the default pose throughout


def test_eval_policy_rrd_records_the_arm_reaching_its_targets(tmp_path):
    from cli import eval as eval_cli

    out, score = tmp_path / "arm.rrd", tmp_path / "score.json"
    expert = "rwmu_rl/behaviour/checkpoints/reach-franka/policy_00800.pt"
    assert eval_cli.main(["policy", "--policy", expert, "--domain", "real", "--episodes", "2", "--rrd", str(out),
                          "--rrd-episodes", "1", "--out", str(score)]) == 0
    rec = read_recording(out)
    steps, x = scalars(rec, "/episode_0/tracking/end_effector_x")
    assert names(rec, "/episode_0/tracking/end_effector_x") == ["target", "end-effector"]
    assert len(steps) == 600  # 12 s at 50 Hz: arm episodes all run to the time-out
    xyz = np.stack([x] + [scalars(rec, f"/episode_0/tracking/end_effector_{c}")[1] for c in "yz"], axis=2)
    target, ee = xyz[:, 0], xyz[:, 1]  # (T, 3) each
    # The target point is the commanded position; the expert reaches each target before the next is drawn.
    np.testing.assert_allclose(np.asarray(rec["/episode_0/robot/target"]["Transform3D:translation"])[:, 0], target,
                               atol=1e-6)
    redrawn = np.flatnonzero(np.abs(np.diff(target, axis=0)).max(1) > 0)
    assert len(redrawn) >= 1
    for t in [*redrawn, len(steps) - 1]:
        assert np.linalg.norm(ee[t] - target[t]) < 0.05
    assert np.linalg.norm(ee[redrawn[0] + 1] - target[redrawn[0] + 1]) > 0.05  # a new target is away from the hand
    assert "fell" not in rec["/info"]["TextDocument:text"][0][0]
    assert {("3D", "/"), ("TimeSeries", "episode_0/tracking/end_effector_x")} <= blueprint_views(out)
