"""Every command, end to end on tiny data, as a user types it."""

import json

import pytest

from cli import data, viz
from rwmu_data.demo import DemoLogConfig, write_demo_log


def run(capsys, *argv):
    code = data.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_demo_then_list_info_validate(env, capsys):
    code, out, _ = run(capsys, "demo", "--duration-s", "4")
    assert code == 0 and "created demo-real@v1" in out and str(env / "catalog" / "demo-real" / "v1") in out
    assert (env / "rwmu-demo" / "demo_real_0.mcap").exists()
    code, out, _ = run(capsys, "list")
    assert code == 0 and "demo-real@v1" in out
    code, out, _ = run(capsys, "info", "demo-real")
    assert code == 0 and "observation.state [45]" in out and "frames by domain: real" in out
    code, out, _ = run(capsys, "info", "demo-real@v1", "--json")
    assert code == 0 and '"content_hash"' in out
    code, out, _ = run(capsys, "validate", "demo-real@v1")
    assert code == 0 and "valid" in out


def test_ingest_and_mix_as_typed(env, capsys):
    for domain, seed in (("sim", 1), ("real", 2)):
        write_demo_log(env / f"{domain}.mcap", "anymal_d", DemoLogConfig(duration_s=6, habits=domain, seed=seed))
        code, out, err = run(capsys, "ingest", "mcap", str(env / f"{domain}.mcap"), "--profile", "anymal_d",
                             "--domain", domain, "--name", f"anymal-{domain}")
        assert code == 0, err
        assert f"created anymal-{domain}@v1" in out
    # Budgets typed as a user types them; sources found in the catalog (the only sim and real ones).
    code, out, err = run(capsys, "mix", "--sim", "0.2k", "--real", "100")
    assert code == 0, err
    assert "domain sim: 200 frames" in out and "domain real: 100 frames" in out and "created anymal-d-mix@v1" in out
    assert "trimmed" in out
    code, out, err = run(capsys, "mix", "--sim", "1M", "--real", "100")
    assert code == 2 and "asked for 1,000,000 frames of domain sim" in err and "Traceback" not in err


def test_inspect_and_profiles(env, capsys):
    write_demo_log(env / "a.mcap", "anymal_d", DemoLogConfig(duration_s=1))
    code, out, _ = run(capsys, "inspect", str(env / "a.mcap"))
    assert code == 0 and "/joint_states" in out and "sensor_msgs/msg/JointState" in out
    code, out, _ = run(capsys, "profiles")
    assert code == 0 and "anymal_d" in out and "unitree_g1" in out and "franka_reach" in out
    code, out, _ = run(capsys, "profiles", "anymal_d")
    assert code == 0 and "9:21  joint_states.position" in out


def test_user_errors_are_one_line(env, capsys):
    (env / "junk.mcap").write_bytes(b"not an mcap file at all")
    code, _, err = run(capsys, "ingest", "mcap", str(env / "junk.mcap"), "--profile", "anymal_d", "--domain", "real",
                       "--name", "x")
    assert code == 2 and "junk.mcap: not an MCAP file" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "ingest", "mcap", str(env / "junk.mcap"), "--profile", "nope", "--domain", "real",
                       "--name", "x")
    assert code == 2 and "unknown profile 'nope'" in err
    code, _, err = run(capsys, "info", "missing@v1")
    assert code == 2 and "no dataset 'missing'" in err


def test_viewer_answers_help(capsys):
    with pytest.raises(SystemExit) as e:
        viz.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert all(cmd in out for cmd in ("dataset", "rollout", "imagine"))


def test_every_data_command_has_help(capsys):
    for cmd in ["demo", "ingest", "inspect", "profiles", "list", "info", "validate", "mix"]:
        with pytest.raises(SystemExit) as e:
            data.main([cmd, "--help"])
        assert e.value.code == 0
    with pytest.raises(SystemExit):
        data.main(["ingest", "mcap", "--help"])
    assert "--sim-from" in capsys.readouterr().out


def test_export_transitions_round_trip(env, capsys):
    import numpy as np
    import pyarrow.parquet as pq

    from rwmu_data.catalog import Catalog
    from rwmu_rl.offline import dataset_transitions
    from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

    write_demo_log(env / "r.mcap", "anymal_d", DemoLogConfig(duration_s=6, habits="real", seed=2))
    assert run(capsys, "ingest", "mcap", str(env / "r.mcap"), "--profile", "anymal_d", "--domain", "real",
               "--name", "r")[0] == 0
    code, out, err = run(capsys, "export", "transitions", "r@v1", "--out", str(env / "r.npz"))
    assert code == 0, err
    d = np.load(env / "r.npz")
    cat = Catalog()
    frames = cat.frames("r@v1")
    tr = dataset_transitions(frames, cat.profile("r@v1"), VelocityTaskConfig.anymal_d())
    n = len(frames) - len(frames.episode_bounds())  # n - 1 pairs per episode
    assert d["observations"].shape == (n, 48) and d["actions"].shape == (n, 12) and d["episode_index"].shape == (n,)
    np.testing.assert_array_equal(d["rewards"], tr["reward"].numpy())
    inside = ~(d["timeouts"] | d["terminals"])[:-1]  # a pair that does not end its episode is followed by the next
    np.testing.assert_array_equal(d["next_observations"][:-1][inside], d["observations"][1:][inside])
    meta = json.loads(str(d["meta"]))
    assert meta["dataset"] == "r@v1" and meta["action_scale"] == 0.5 and meta["dt_s"] == 0.02 and meta["transitions"] == n
    assert f"{n:,} transitions" in out
    assert run(capsys, "export", "transitions", "r@v1", "--out", str(env / "r.parquet"))[0] == 0
    table = pq.read_table(env / "r.parquet")
    assert table.num_rows == n and json.loads(table.schema.metadata[b"rwmu"])["task"] == "anymal-velocity"
    np.testing.assert_array_equal(np.stack(table["observations"].to_numpy(zero_copy_only=False)), d["observations"])
    code, _, err = run(capsys, "export", "transitions", "r@v1", "--out", str(env / "r.npz"))
    assert code == 2 and "exists" in err
