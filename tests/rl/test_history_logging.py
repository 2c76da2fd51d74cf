"""`rwmu-train behaviour --log-history`: a PPO run's rollouts as robot logs, ingested as the tier "history"."""

import numpy as np
import pytest
import torch

from cli.data import main as data_main
from cli.train import main as train_main
from rwmu_data.catalog import Catalog
from rwmu_data.ingest import IngestConfig, read_log
from rwmu_data.profile import load_profile
from rwmu_rl.behaviour.ppo import BehaviourConfig, load_policy, train_behaviour
from rwmu_rl.collect.history import HistoryConfig, HistoryLogger
from rwmu_rl.envs.velocity_env import VelocityEnv, world_config
from rwmu_rl.errors import CollectError, PolicyError
from rwmu_rl.tasks.state import join_features

LOGGED = 2
"""Envs logged of the 8 trained."""
STEPS = 64
"""PPO steps per env per iteration: 2 x 64 steps, long enough for the initial policy (std 1.0) to fall."""


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    """A 2-iteration run through the CLI with the true states of the logged envs, recorded around each step."""
    root = tmp_path_factory.mktemp("history")
    profile = load_profile("anymal_d")
    truth: list[list[tuple[str, np.ndarray | None]]] = [[] for _ in range(LOGGED)]
    step = VelocityEnv.step

    def recording_step(self, actions):
        if not truth[0]:  # the state the first step starts from: the logs' first frame
            now = join_features(profile, self.robot.state(noisy=False))["observation.state"]
            for k in range(LOGGED):
                truth[k].append(("start", now[k].double().numpy()))
        out = step(self, actions)
        reached = join_features(profile, self.last_state)["observation.state"]  # before any reset
        now = join_features(profile, self.robot.state(noisy=False))["observation.state"]
        for k in range(LOGGED):
            truth[k].append(("step", reached[k].double().numpy()))
            if out[2][k]:
                truth[k].append(("failure" if self.last_terminated[k] else "end", None))
                truth[k].append(("start", now[k].double().numpy()))
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(VelocityEnv, "step", recording_step)
        assert train_main(["behaviour", "--num-envs", "8", "--iterations", "2", "--steps-per-env", str(STEPS),
                           "--out", str(root / "run"), "--log-history", str(root / "logs"),
                           "--log-envs", str(LOGGED)]) == 0
        mp.setenv("RWMU_CATALOG", str(root / "catalog"))
        mp.setenv("HF_HOME", str(root / "hf"))
        files = sorted((root / "logs").glob("*.mcap"))
        assert data_main(["ingest", "mcap", *map(str, files), "--profile", "anymal_d", "--domain", "sim",
                          "--name", "history", "--min-frames", "1"]) == 0
    return {"root": root, "files": files, "truth": truth, "catalog": Catalog(root / "catalog")}


def _episodes(truth: list[tuple[str, np.ndarray | None]]) -> list[tuple[str, np.ndarray]]:
    """The simulator's episodes of one env as a dataset holds them: (how each ended, its states), split at each
    reset. A failure keeps its fallen state (no policy answers it: its frame is the one kept without an action); a
    time-out's last state, which no action answers either, is not a frame."""
    episodes, states = [], []
    for kind, state in truth:
        if kind in ("failure", "end"):
            episodes.append((kind, np.stack(states if kind == "failure" else states[:-1])))
            states = []
        else:
            states.append(state)
    return episodes + [("end", np.stack(states[:-1]))]  # the run stops: a time-out


def test_history_ingests_as_its_tier_with_the_simulators_states_and_failures(history):
    catalog = history["catalog"]
    assert [f.name for f in history["files"]] == ["sim_history_it00000_env000.mcap", "sim_history_it00000_env001.mcap"]
    frames = catalog.frames(catalog.resolve("history"))
    assert {ep["tier"] for ep in frames.episodes} == {"history"}  # read from the logs' rwmu.history record
    sources = catalog.lineage(catalog.resolve("history"))["sources"]
    made = [s["report"]["metadata"]["rwmu.history"] for s in sources]
    assert [(m["iteration"], m["last_iteration"], m["env"], m["tier"]) for m in made] == \
        [("0", "1", "0", "history"), ("0", "1", "1", "history")]
    assert made[0]["task"] == "anymal-velocity" and made[0]["seed"] == "0" and made[0]["randomize"] == "True"
    bounds = frames.episode_bounds()
    failures = 0
    for k, path in enumerate(history["files"]):
        expected = _episodes(history["truth"][k])
        ours = [(frames.episodes[i]["outcome"], lo, hi) for i, (lo, hi) in enumerate(bounds)
                if frames.episodes[i]["source"]["file"] == path.name]
        assert [o for o, _, _ in ours] == [kind for kind, _ in expected]
        for (outcome, lo, hi), (_, states) in zip(ours, expected):
            # Every frame is the state the physics reached, the domain's sensor noise left out; a failure's last
            # frame is its fallen state, marked next.done, and no other frame is.
            np.testing.assert_array_equal(frames.columns["observation.state"][lo:hi], states.astype(np.float32))
            done = frames.columns["next.done"][lo:hi].reshape(-1).astype(bool)
            assert done[-1] == (outcome == "failure") and not done[:-1].any()
            failures += outcome == "failure"
    assert failures >= 1  # the initial policy under randomisation falls within 2.6 s


def test_the_logger_leaves_the_training_as_it_was(history, tmp_path):
    config = BehaviourConfig.for_task("anymal-velocity", num_envs=8, iterations=2)
    config.ppo = type(config.resolved_ppo)(**{**vars(config.resolved_ppo), "num_steps_per_env": STEPS})
    train_behaviour(config, tmp_path / "plain")
    logged = load_policy(history["root"] / "run" / "policy_00002.pt").actor.state_dict()
    plain = load_policy(tmp_path / "plain" / "policy_00002.pt").actor.state_dict()
    assert logged.keys() == plain.keys() and all(torch.equal(logged[k], plain[k]) for k in plain)


def test_a_fresh_run_refuses_a_folder_of_logs(history, tmp_path):
    with pytest.raises(PolicyError, match="already holds MCAP logs"):
        train_behaviour(BehaviourConfig(num_envs=2, iterations=1), tmp_path / "run",
                        history=HistoryConfig(out=str(history["root"] / "logs")))
    with pytest.raises(CollectError, match="integer >= 1"):
        HistoryConfig(out=str(tmp_path), every=0)


def test_every_other_iteration_gives_one_file_per_logged_iteration(tmp_path):
    """Iterations 0 and 2 of 0-3 (5 steps each) are logged, each a file of its own; 1 and 3 are not."""
    env = VelocityEnv(world_config("sim", num_envs=3, randomize=True, record_substeps=True))
    logger = HistoryLogger(env, HistoryConfig(out=str(tmp_path), num_envs=2, every=2), task="anymal-velocity",
                           seed=0, randomize=True, steps_per_iteration=5)
    logger.begin_chunk(0, 3)
    for _ in range(4 * 5):
        logger.step(torch.zeros(3, 12))
    logger.end_chunk()
    logger.close()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [f"sim_history_it{it:05d}_env{i:03d}.mcap" for it in (0, 2) for i in (0, 1)]
    profile = load_profile("anymal_d")
    for path in sorted(tmp_path.iterdir()):
        episodes, report = read_log(path, profile, IngestConfig(min_frames=1))
        meta = report.metadata["rwmu.history"]
        assert meta["iteration"] == meta["last_iteration"] == str(int(path.name.split("_it")[1][:5]))
        # The 5 states its 5 steps' actions answer; the state its last step reached is answered in iteration 1 or 3,
        # unlogged, so it is not a frame.
        assert sum(len(ep) for ep in episodes) == 5
    with pytest.raises(CollectError, match="exceeds"):
        HistoryLogger(env, HistoryConfig(out=str(tmp_path), num_envs=4), task="anymal-velocity", seed=0,
                      randomize=True, steps_per_iteration=5)
