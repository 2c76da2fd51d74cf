"""Mixing: exact budgets of whole episodes, deterministic for a seed, recorded in lineage."""

import numpy as np
import pytest

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY, read_frames
from rwmu_data.errors import MixError
from rwmu_data.mix import Budget, MixConfig, default_mix_name, default_sources, make_budgets, mix, parse_budget
from tests.factories import make_dataset


@pytest.fixture
def catalog(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    cat = Catalog(tmp_path / "catalog")
    # sim: 5 episodes of 100 frames; state[:, 0] counts rows 0..499. real: 3 x 80, rows 0..239.
    make_dataset(cat, "sim", [100] * 5, domain="sim", failed=[True, False, True, False, True])
    make_dataset(cat, "real", [80] * 3, domain="real")
    return cat


@pytest.mark.parametrize("text,value", [("800k", 800_000), ("1.2M", 1_200_000), ("200000", 200_000),
                                        ("200_000", 200_000), ("1m", 1_000_000), ("2.5k", 2_500),
                                        ("4.1M", 4_100_000), ("16.1k", 16_100), ("8.2M", 8_200_000),
                                        ("2.01M", 2_010_000), ("32.2k", 32_200)])
def test_parse_budget(text, value):
    assert parse_budget(text) == value


@pytest.mark.parametrize("text", ["", "abc", "1.5", "0", "-5k", "1.2345k", "10G"])
def test_parse_budget_rejects(text):
    with pytest.raises(MixError):
        parse_budget(text)


def _mix(catalog, sim, real, seed=0, name="mix"):
    budgets = [Budget(field="domain", value="sim", frames=sim, sources=["sim@v1"]),
               Budget(field="domain", value="real", frames=real, sources=["real"])]
    return mix(catalog, MixConfig(name=name, budgets=budgets, seed=seed))


def test_exact_budgets_whole_episodes_and_one_trim(catalog):
    res = _mix(catalog, sim=250, real=160)
    assert res.taken == {"domain sim": 250, "domain real": 160}
    # sim: 250 = 100 + 100 + 50, so two whole episodes and one trimmed; real: 160 = 80 + 80, none trimmed.
    assert res.episodes == {"domain sim": 3, "domain real": 2}
    assert len(res.trimmed) == 1 and "trimmed from 100 to 50 frames" in res.trimmed[0]
    fr = read_frames(catalog.path(res.ref))
    lengths = np.diff(fr.episode_bounds(), axis=1).ravel().tolist()
    assert lengths == [100, 100, 50, 80, 80]
    assert [e["domain"] for e in fr.episodes] == ["sim"] * 3 + ["real"] * 2
    # Each output episode is a contiguous run of its parent's rows, from the parent's first frame.
    for ep, (lo, hi) in zip(fr.episodes, fr.episode_bounds()):
        first = ep["parent"]["episode_index"] * (100 if ep["domain"] == "sim" else 80)
        np.testing.assert_array_equal(fr.columns["observation.state"][lo:hi, 0], np.arange(first, first + hi - lo))
    # The trimmed episode has no failure flag; whole failed sim episodes keep theirs.
    trimmed = fr.episodes[2]["parent"]
    assert not fr.columns[DONE_KEY][fr.episode_bounds()[2][0]:fr.episode_bounds()[2][1]].any()
    for i, ep in enumerate(fr.episodes[:2]):
        lo, hi = fr.episode_bounds()[i]
        assert fr.columns[DONE_KEY][hi - 1] == (ep["parent"]["episode_index"] % 2 == 0)
    lin = catalog.lineage(res.ref)
    assert {p["dataset"] for p in lin["parents"]} == {"sim@v1", "real@v1"}
    assert lin["seed"] == 0 and lin["parameters"]["trimmed"] == res.trimmed
    assert lin["frames_by_domain"] == {"real": 160, "sim": 250}
    assert trimmed["frames"] == 50
    assert catalog.validate(res.ref) == []


def test_same_seed_same_mix_other_seed_other_order(catalog):
    a = read_frames(catalog.path(_mix(catalog, 250, 160, seed=3).ref))
    b = read_frames(catalog.path(_mix(catalog, 250, 160, seed=3).ref))
    c = read_frames(catalog.path(_mix(catalog, 250, 160, seed=4).ref))
    for k in a.columns:
        np.testing.assert_array_equal(a.columns[k], b.columns[k])
    order = [e["parent"]["episode_index"] for e in a.episodes]
    assert order != [e["parent"]["episode_index"] for e in c.episodes]


def test_asking_for_more_than_the_sources_hold(catalog):
    with pytest.raises(MixError, match=r"asked for 600 frames of domain sim but the sources hold 500 \(sim@v1: 500\)"):
        _mix(catalog, sim=600, real=10)
    assert catalog.versions("mix") == []


def test_tiers(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    cat = Catalog(tmp_path / "c")
    make_dataset(cat, "tiers", [60, 60, 60, 60], tiers=["random", "expert", "random", "expert"])
    res = mix(cat, MixConfig(name="re", budgets=[Budget(field="tier", value="random", frames=90, sources=["tiers"]),
                                                 Budget(field="tier", value="expert", frames=120, sources=["tiers"])],
                             min_episode_frames=20))
    fr = read_frames(cat.path(res.ref))
    assert [e["tier"] for e in fr.episodes] == ["random", "random", "expert", "expert"]
    assert cat.lineage(res.ref)["frames_by_tier"] == {"expert": 120, "random": 90}


def test_config_errors():
    with pytest.raises(MixError, match="at least one budget"):
        MixConfig(name="m", budgets=[])
    with pytest.raises(MixError, match="not both"):
        MixConfig(name="m", budgets=[Budget(field="domain", value="sim", frames=1),
                                     Budget(field="tier", value="expert", frames=1)])


def test_default_sources(catalog):
    assert default_sources(catalog, "sim", "anymal_d") == ["sim@v1"]
    make_dataset(catalog, "sim2", [50], domain="sim")
    with pytest.raises(MixError, match="several sim-only datasets"):
        default_sources(catalog, "sim", None)
    with pytest.raises(MixError, match="no real-only dataset.*franka"):
        default_sources(catalog, "real", "franka_reach")


def test_make_budgets_picks_sources_own_then_shared_then_the_catalogs(catalog):
    make_dataset(catalog, "sim2", [50], domain="sim")
    budgets = make_budgets(catalog, sim="200", real="0.1k", sim_from=["sim2@v1"], sources=["sim@v1", "real@v1"])
    assert [(b.label, b.frames, b.sources) for b in budgets] == [
        ("domain sim", 200, ["sim2@v1"]),  # its own --sim-from wins over --from
        ("domain real", 100, ["sim@v1", "real@v1"])]  # no --real-from: the shared --from
    only_real = make_budgets(catalog, real="100")
    assert [(b.label, b.sources) for b in only_real] == [("domain real", ["real@v1"])]  # the one real-only dataset
    tiers = make_budgets(catalog, tiers=["expert=250", "random=1k"], sources=["sim@v1"])
    assert [(b.label, b.frames, b.sources) for b in tiers] == [("tier expert", 250, ["sim@v1"]),
                                                               ("tier random", 1000, ["sim@v1"])]


@pytest.mark.parametrize("kwargs,match", [({}, "give budgets"),
                                          ({"tiers": ["expert"], "sources": ["sim"]}, "must be TIER=BUDGET"),
                                          ({"tiers": ["expert=250"]}, "need their sources"),
                                          ({"sim": "1x", "sim_from": ["sim"]}, "budget '1x'")])
def test_make_budgets_refuses(catalog, kwargs, match):
    with pytest.raises(MixError, match=match):
        make_budgets(catalog, **kwargs)


def test_default_mix_name_is_the_first_sources_profile(catalog):
    budgets = make_budgets(catalog, real="100", sim="100", sim_from=["sim"])
    assert default_mix_name(catalog, budgets) == "anymal-d-mix"  # anymal_d, underscore as dash


def test_a_source_given_twice_is_refused(catalog):
    budgets = [Budget(field="domain", value="sim", frames=600, sources=["sim@v1", "sim@v1"])]
    with pytest.raises(MixError, match="more than once"):
        mix(catalog, MixConfig(name="dup", budgets=budgets))
    assert catalog.versions("dup") == []


def test_no_piece_shorter_than_a_training_window(tmp_path, monkeypatch):
    # 100 + 100 leaves 1 frame of a 201 budget: the second episode gives up 49 frames, the third is cut to 50.
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    cat = Catalog(tmp_path / "c")
    make_dataset(cat, "s", [100, 100, 100], domain="sim")
    res = mix(cat, MixConfig(name="m", budgets=[Budget(field="domain", value="sim", frames=201, sources=["s"])]))
    lengths = sorted(e["parent"]["frames"] for e in read_frames(cat.path(res.ref)).episodes)
    assert lengths == [50, 51, 100] and len(res.trimmed) == 2
    with pytest.raises(MixError, match="at least 50 frames add up to exactly 30 frames"):
        mix(cat, MixConfig(name="m", budgets=[Budget(field="domain", value="sim", frames=30, sources=["s"])]))


def test_an_earlier_long_episode_gives_up_frames_when_the_last_one_taken_is_short():
    # 100 + 60 leave 30 of 190: the 60-frame episode cannot spare 20 and stay at 50, so the 100-frame one gives
    # 20 (to 80) and the next is cut to 50: 80 + 60 + 50 = 190, two trims, none below 50.
    from rwmu_data.mix import _draw

    take = _draw([("a", 0, 100), ("a", 1, 60), ("a", 2, 100), ("a", 3, 100)], 190, 50, "sim")
    assert take == [("a", 0, 80), ("a", 1, 60), ("a", 2, 50)]
    with pytest.raises(MixError, match="add up to exactly 140"):  # 60 + 60 leave 20; neither can spare 30
        _draw([("a", 0, 60), ("a", 1, 60), ("a", 2, 100)], 140, 50, "sim")


def test_rewards_travel_through_a_mix_and_a_trimmed_episode_ends_on_zero(catalog):
    from rwmu_data.dataset import REWARD_KEY
    from rwmu_data.errors import CatalogError
    from rwmu_rl.offline.reward_column import add_rewards

    sim, _ = add_rewards(catalog, "sim@v1")  # sim@v2
    parent = read_frames(catalog.path(sim))
    res = mix(catalog, MixConfig(name="rm", budgets=[Budget(field="domain", value="sim", frames=250,
                                                            sources=["sim@v2"])]))
    fr = read_frames(catalog.path(res.ref))
    for ep, (lo, hi) in zip(fr.episodes, fr.episode_bounds()):
        src = ep["parent"]["episode_index"] * 100
        expected = parent.columns[REWARD_KEY][src:src + hi - lo, 0].copy()
        if hi - lo < 100:  # trimmed: its new last frame has no next frame here
            assert expected[-1] != 0.0
            expected[-1] = 0.0
        np.testing.assert_array_equal(fr.columns[REWARD_KEY][lo:hi, 0], expected)
    with pytest.raises(CatalogError, match="rewards on every episode or on none"):
        mix(catalog, MixConfig(name="bad", budgets=[Budget(field="domain", value="sim", frames=200,
                                                           sources=["sim@v2"]),
                                                    Budget(field="domain", value="real", frames=80,
                                                           sources=["real"])]))
    assert catalog.versions("bad") == []  # nothing half-written is left as a version
