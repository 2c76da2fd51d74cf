"""``rwmu-data``: robot logs in, versioned LeRobot datasets out."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from cli.common import (
    add_catalog_arg,
    assignment,
    count,
    finite_numbers,
    positive_seconds,
    run_main,
    seed,
    writing_under,
)
from rwmu_data.counts import fmt_count
from rwmu_data.dataset import MIN_EPISODE_FRAMES
from rwmu_rl.envs.domains import RANDOMIZE_MODES
from rwmu_rl.tasks.registry import TASKS

EPILOG = """examples:
  rwmu-data demo                                   write a demo robot log and ingest it
  rwmu-data inspect robot.mcap                     what a log holds and whether it decodes
  rwmu-data ingest mcap logs/*.mcap --profile anymal_d --domain real --name anymal-real
  rwmu-data list                                   datasets in the catalog
  rwmu-data info anymal-real@v1                    features, episodes, lineage, stats
  rwmu-data validate anymal-real@v1                re-hash and check frames and stats
  rwmu-data export transitions anymal-real@v1 --out real.npz   flat (s, a, r, s', done) for other learners
  rwmu-data mix --sim 800k --real 200k             a sim:real mixture of the latest datasets
  rwmu-data mix --tier random=250k --tier expert=250k --from anymal-tiers@v1 --name anymal-re
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-data", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_catalog_arg(p, top=True)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("demo", help="write a small demo robot log (MCAP) and ingest it into the catalog",
                       description="Write a synthetic ANYmal-D-like log the way a real robot logs (multi-rate "
                                   "topics, jitter, drops) and ingest it as a dataset version.")
    d.add_argument("--out", type=Path, default=Path("rwmu-demo"), help="folder for the demo log (default: %(default)s)")
    d.add_argument("--name", default="demo-real", help="dataset name (default: %(default)s)")
    d.add_argument("--duration-s", type=positive_seconds, default=30.0, help="seconds of log (default: %(default)s)")
    d.add_argument("--seed", type=seed, default=0)
    add_catalog_arg(d)

    ing = sub.add_parser("ingest", help="turn robot logs into a dataset version")
    ing_sub = ing.add_subparsers(dest="format", required=True, metavar="FORMAT")
    m = ing_sub.add_parser("mcap", help="ingest MCAP files (ROS 2 CDR, protobuf or JSON channels)",
                           description="Decode each file with the schemas it embeds, resample the profile's topics "
                                       "onto the exact fps grid (as-of, max age) and write one new version.")
    m.add_argument("files", nargs="+", type=Path, help="MCAP files; each is at least one episode")
    m.add_argument("--profile", required=True, help="shipped profile name (see `rwmu-data profiles`) or a .toml path")
    m.add_argument("--domain", required=True, choices=["sim", "real"], help="where the logs come from")
    m.add_argument("--name", required=True, help="dataset name; a new version name@vN is created")
    m.add_argument("--tier", choices=["random", "medium", "expert", "mixed", "perturbed", "history"],
                   help="behaviour tier, if known; perturbed: a behaviour's actions under added noise; history: a PPO "
                        "training run's rollouts (default: the tier a log from `rwmu-data collect` or `rwmu-train "
                        "behaviour --log-history` records, else none)")
    m.add_argument("--timeline", choices=["header", "log"], default="header",
                   help="header: header stamps where messages have them, log_time elsewhere; log: log_time "
                        "everywhere (default: %(default)s)")
    m.add_argument("--gap-s", type=positive_seconds, default=0.5, help="a silence longer than this splits episodes (default: %(default)s)")
    m.add_argument("--min-frames", type=int, default=MIN_EPISODE_FRAMES, help="drop shorter episodes (default: %(default)s)")
    m.add_argument("--topic", action="append", default=[], type=assignment, metavar="STREAM=/TOPIC",
                   help="override a profile topic, e.g. --topic imu=/sensors/imu (repeatable)")
    m.add_argument("--keep-damaged", action="store_true",
                   help="keep the messages of chunks that fail their CRC (the report and the lineage say so); "
                        "default: drop them")
    m.add_argument("--drop-nonfinite", action="store_true",
                   help="drop frames holding NaN or inf, and say so in the lineage; default: refuse the file")
    m.add_argument("--workers", type=count, default=1,
                   help="decode this many files at once in worker processes; the version is the same as a serial "
                        "ingest's, byte for byte (default: %(default)s)")
    m.add_argument("--ray", metavar="ADDRESS",
                   help="decode each file as a task on a Ray cluster (pip install 'rwmu[ray]'): local (start one "
                        "here with --workers CPUs), auto (join the running one) or ray://HOST:PORT; every node needs "
                        "rwmu and the files at the same paths; the merge and the commit stay here (default: off)")
    add_catalog_arg(m)

    lr = ing_sub.add_parser("lerobot", help="bring an existing LeRobot v3 dataset into the catalog",
                            description="Read a LeRobot v3 dataset folder (one edited with lerobot-edit-dataset, or "
                                        "a robot dataset on disk), check its features against --profile (keys, "
                                        "widths, fps) and write it as a new version. Domain, tier and source come "
                                        "from the dataset's rwmu_* episode columns where it has them, else from "
                                        "--domain and --tier.",
                            epilog="example:\n  rwmu-data ingest lerobot ~/datasets/anymal-real-clean --profile "
                                   "anymal_d --domain real --name anymal-real-clean",
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    lr.add_argument("path", type=Path, help="the dataset's root folder (meta/info.json, data/)")
    lr.add_argument("--profile", required=True, help="shipped profile name (see `rwmu-data profiles`) or a .toml path")
    lr.add_argument("--name", required=True, help="dataset name; a new version name@vN is created")
    lr.add_argument("--domain", choices=["sim", "real"],
                    help="domain of episodes whose metadata does not say (default: required only then)")
    lr.add_argument("--tier", choices=["random", "medium", "expert", "mixed"],
                    help="tier of episodes whose metadata does not say (default: unknown)")
    lr.add_argument("--rename", action="append", default=[], type=assignment, metavar="SOURCE=FEATURE",
                    help="read the profile's FEATURE from the dataset's SOURCE key, e.g. "
                         "--rename observation.state=observation.state (repeatable; default: same keys)")
    lr.add_argument("--done", choices=["failure", "ignore"], default="failure",
                    help="the source's next.done: rwmu's failure marker (on the last frame of a failed episode), "
                         "or ignore it when it marks every episode end (default: %(default)s)")
    lr.add_argument("--min-frames", type=int, default=MIN_EPISODE_FRAMES,
                    help="drop shorter episodes (default: %(default)s)")
    lr.add_argument("--drop-nonfinite", action="store_true",
                    help="drop frames holding NaN or inf (an episode is split around them), and say so in the "
                         "lineage; default: refuse the dataset")
    add_catalog_arg(lr)

    c = sub.add_parser("collect", help="drive the MuJoCo robot with behaviour policies and log it like a robot (MCAP)",
                       description="Roll out behaviour policies in the batched MuJoCo robot of --task and write one "
                                   "MCAP log per env with its profile's ROS 2 topics: clean 50 Hz logs for sim, a real "
                                   "robot's habits for real (quadruped and humanoid: 400/200/100/50 Hz topics and the paper's "
                                   "safety-box commands; arm: joint states 500 Hz, end-effector pose 100 Hz; all with "
                                   "jittered stamps, 1% drops and sensor noise). With --ingest NAME the logs become a "
                                   "dataset version. --transitions counts the control steps of episodes that ingest keeps (at least "
                                   "--min-frames long); ingest may still drop a few frames a real robot's log lacks, "
                                   "so ask `mix` for what `rwmu-data info` reports.",
                       epilog="examples:\n  rwmu-data collect --tier expert --domain real --transitions 200k "
                              "--out logs/real --ingest anymal-real\n  rwmu-data collect --tier mixed --domain sim "
                              "--transitions 800k --out logs/sim --ingest anymal-sim\n  rwmu-data collect --task "
                              "reach-franka --tier expert --domain real --transitions 50k --out logs/franka-real "
                              "--ingest franka-real",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    c.add_argument("--task", default="anymal-velocity", choices=list(TASKS),
                   help="robot and task (default: %(default)s)")
    c.add_argument("--tier", required=True, choices=["random", "medium", "expert", "mixed"])
    c.add_argument("--domain", required=True, choices=["sim", "real"])
    c.add_argument("--transitions", required=True, help="control steps to record, e.g. 200k")
    c.add_argument("--out", required=True, type=Path, help="folder for the MCAP logs")
    c.add_argument("--policy", action="append", default=[], type=Path, metavar="CKPT",
                   help="policy checkpoint(s), repeatable: one is drawn per episode (default: the checkpoints of "
                        "--tier in --tiers-from)")
    c.add_argument("--tiers-from", type=Path, metavar="DIR",
                   help="a tiers folder (tiers.json and its checkpoints, as `rwmu-train tiers` or `walker-tiers` "
                        "write one) (default: the task's shipped tiers)")
    c.add_argument("--num-envs", type=int, default=16, help="robots in parallel = log files (default: %(default)s)")
    c.add_argument("--randomize", nargs="?", const="full", default="none", choices=RANDOMIZE_MODES,
                   help="sim only: draw the dynamics per episode from ranges that cover the real gap; `full` (the "
                        "bare flag) adds training-time sensor noise and pushes, `dynamics` only the physics "
                        "(friction, payload, motor strength, latency, joint friction and damping), clean data for "
                        "a world model (default: %(default)s)")
    c.add_argument("--deterministic", action="store_true", help="mean actions instead of sampled ones")
    c.add_argument("--action-noise", type=float, default=0.0, metavar="STD",
                   help="perturbation data for a world model: add a temporally correlated perturbation to every "
                        "action, its std (policy units) drawn per episode in [0, STD], so the logs hold joint "
                        "motions the behaviour never takes, from nudges to falls; their episodes are labelled tier "
                        "'perturbed'; 0: none (default: %(default)s)")
    c.add_argument("--noise-correlation", type=float, default=0.95, metavar="RHO",
                   help="per-step correlation of --action-noise; 0.95 at 50 Hz lasts about 0.4 s (default: "
                        "%(default)s)")
    c.add_argument("--failure-rule", choices=["paper", "thigh"], default="paper",
                   help="legged robots: what ends an episode as a failure (its last frame next.done). paper: base "
                        "contact or tilt past 70 deg, a thigh contact is a penalty (rwm-u.tex); thigh: a thigh "
                        "contact too, rwmu's rule before the twentieth session (default: %(default)s)")
    c.add_argument("--seed", type=seed, default=0)
    c.add_argument("--ingest", metavar="NAME", help="ingest the logs into the catalog as NAME@vN")
    c.add_argument("--min-frames", type=int, default=MIN_EPISODE_FRAMES,
                   help="shorter episodes do not count towards --transitions and are not ingested (default: %(default)s)")
    add_catalog_arg(c)

    ex = sub.add_parser("export", help="a dataset version in another shape, for other libraries' learners")
    ex_sub = ex.add_subparsers(dest="what", required=True, metavar="WHAT")
    tr = ex_sub.add_parser("transitions", help="flat offline-RL transitions (obs, action, reward, next obs, terminal, "
                                               "time-out, episode) scored by the task's rewards",
                           description="One row per in-episode pair of consecutive frames, as rwmu's own offline "
                                       "learners see them: observations and next_observations (the task env's policy "
                                       "observation), actions in raw policy units (joint targets = default pose + "
                                       "action_scale * action), rewards (the task's, dt-scaled), terminals, timeouts "
                                       "and episode_index; units, task, reward weights and the dataset's content hash "
                                       "in the file's metadata. Load with numpy.load(FILE) or pyarrow/pandas.",
                           epilog="example:\n  rwmu-data export transitions anymal-mix@v1 --out anymal-mix.npz\n"
                                  "  python -c \"import numpy as np; d = np.load('anymal-mix.npz'); "
                                  "print(d['observations'].shape, d['meta'])\"",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    tr.add_argument("dataset", metavar="NAME@vN", help="dataset version (velocity tasks: anymal_d, unitree_g1)")
    tr.add_argument("--out", type=Path, required=True, help="FILE.npz or FILE.parquet; never overwritten")
    add_catalog_arg(tr)

    rw = sub.add_parser("reward", help="a new version with next.reward: the task's reward of every logged step",
                        description="Score every step of a dataset version with its task's reward terms (the "
                                    "rewards rwmu's offline learners and `export transitions` use: dt-scaled, "
                                    "the paper's weights) and write the frames plus a next.reward column as a new "
                                    "version: at frame t the reward of the step t -> t + 1, 0 on an episode's last "
                                    "frame. The task, weights and dt go into the lineage; the parent is untouched.",
                        epilog="example:\n  rwmu-data reward anymal-mix@v1        # -> anymal-mix@v2 with rewards",
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    rw.add_argument("dataset", metavar="NAME@vN", help="dataset version (velocity tasks: anymal_d, unitree_g1)")
    rw.add_argument("--name", help="name of the new version (default: the dataset's own name, next version)")
    add_catalog_arg(rw)

    i = sub.add_parser("inspect", help="list a log's channels, types, counts, rates and whether each decodes")
    i.add_argument("file", type=Path)
    i.add_argument("--json", action="store_true", help="print everything as JSON")

    pr = sub.add_parser("profiles", help="list robot profiles, or show one's layout")
    pr.add_argument("profile", nargs="?", help="profile name or .toml path to show")

    ls = sub.add_parser("list", help="datasets and versions in the catalog")
    ls.add_argument("--json", action="store_true", help="print a list of versions as JSON")
    add_catalog_arg(ls)

    inf = sub.add_parser("info", help="features, episodes, frames per domain/tier, lineage and stats of a version")
    inf.add_argument("dataset", help="name or name@vN")
    inf.add_argument("--json", action="store_true", help="print everything as JSON")
    add_catalog_arg(inf)

    v = sub.add_parser("validate", help="re-hash a version and check its frames and stats (exit 1 if invalid)")
    v.add_argument("dataset", help="name or name@vN")
    add_catalog_arg(v)

    mx = sub.add_parser("mix", help="mix datasets to exact transition budgets (whole episodes, seeded)",
                        description="Take whole episodes in a seeded random order until each budget is met "
                                    "exactly (the last episode is trimmed if needed). Budgets: 200000, 800k, 1.2M.",
                        epilog="examples:\n  rwmu-data mix --sim 800k --real 200k\n"
                               "  rwmu-data mix --sim 800k --real 200k --sim-from anymal-sim@v1 "
                               "--real-from anymal-real@v1 --name anymal-8-2\n"
                               "  rwmu-data mix --tier random=250k --tier expert=250k --from anymal-tiers@v1",
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    mx.add_argument("--sim", help="frames of sim-domain episodes")
    mx.add_argument("--real", help="frames of real-domain episodes")
    mx.add_argument("--sim-from", action="append", default=[], metavar="NAME@vN", help="sources for --sim")
    mx.add_argument("--real-from", action="append", default=[], metavar="NAME@vN", help="sources for --real")
    mx.add_argument("--tier", action="append", default=[], metavar="TIER=BUDGET",
                    help="frames of a behaviour tier, e.g. expert=250k (repeatable)")
    mx.add_argument("--from", dest="from_", action="append", default=[], metavar="NAME@vN",
                    help="sources for --tier budgets (and for --sim/--real when no --sim-from/--real-from)")
    mx.add_argument("--profile", help="when sources are found in the catalog: the profile they must have")
    mx.add_argument("--name", help="output dataset name (default: PROFILE-mix)")
    mx.add_argument("--seed", type=seed, default=0, help="episode draw order (default: %(default)s)")
    add_catalog_arg(mx)
    return finite_numbers(p)


def cmd_demo(args) -> None:
    from rwmu_data.demo import DemoLogConfig, write_demo_log
    from rwmu_data.errors import RwmuError
    from rwmu_data.profile import load_profile

    if args.out.exists() and not args.out.is_dir():
        raise RwmuError(f"--out {args.out} is a file; the demo writes a folder: pass a folder path")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "demo_real_0.mcap"
    t = time.perf_counter()
    write_demo_log(path, "anymal_d", DemoLogConfig(duration_s=args.duration_s, habits="real", seed=args.seed))
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {args.duration_s:g} s of a real-like ANYmal D log) "
          f"in {time.perf_counter() - t:.1f} s")
    _ingest([path], load_profile("anymal_d"), "real", args.name, args.catalog, None, None)


def cmd_ingest(args) -> None:
    from rwmu_data.ingest import IngestConfig
    from rwmu_data.profile import load_profile

    if args.format == "lerobot":
        return _ingest_lerobot(args)
    profile = load_profile(args.profile, dict(args.topic))
    config = IngestConfig(timeline=args.timeline, gap_s=args.gap_s, min_frames=args.min_frames,
                          keep_damaged=args.keep_damaged, drop_nonfinite=args.drop_nonfinite)
    _ingest(args.files, profile, args.domain, args.name, args.catalog, args.tier, config, workers=args.workers,
            ray_address=args.ray)


def _ingest_lerobot(args) -> None:
    from rwmu_data.catalog import Catalog
    from rwmu_data.ingest_lerobot import ingest_lerobot
    from rwmu_data.profile import load_profile

    catalog = Catalog(args.catalog)
    t = time.perf_counter()
    ref, rep = ingest_lerobot(args.path, load_profile(args.profile), name=args.name, catalog=catalog,
                              domain=args.domain, tier=args.tier, rename=dict(args.rename), done=args.done,
                              min_frames=args.min_frames, drop_nonfinite=args.drop_nonfinite)
    print(f"created {ref}: {rep.frames:,} frames in {rep.episodes} episode(s) ({rep.failures} failed) from "
          f"{args.path} in {time.perf_counter() - t:.1f} s; domain and tier from {rep.metadata_from}")
    if rep.dropped_short_episodes:
        print(f"  dropped {rep.dropped_short_episodes} episode(s) under {args.min_frames} frames")
    for key, n in rep.nonfinite.items():
        print(f"  dropped {n:,} frames with NaN or inf in {key} (--drop-nonfinite)")
    if rep.ignored_features:
        print(f"  not in profile {args.profile}, left out: {', '.join(rep.ignored_features)}")
    print(f"  at {catalog.path(ref)}")
    print(f"  next: rwmu-data info {ref}")


def _ingest(files, profile, domain, name, catalog_root, tier, config, workers: int = 1,
            ray_address: str | None = None) -> None:
    """Ingest MCAP logs (for `ingest mcap`, `demo` and `collect --ingest`), a line per file as it is read."""
    from cli.data_report import format_file_report
    from rwmu_data.catalog import Catalog
    from rwmu_data.ingest import ingest_logs

    catalog = Catalog(catalog_root)
    t = time.perf_counter()
    ref, reports = ingest_logs(files, profile, domain=domain, name=name, catalog=catalog, config=config, tier=tier,
                               on_file=lambda rep: print(format_file_report(rep)), workers=workers,
                               ray_address=ray_address)
    dt = time.perf_counter() - t
    frames = sum(r.frames for r in reports)
    msgs = sum(sum(r.messages.values()) for r in reports)
    print(f"created {ref}: {frames:,} frames at {profile.fps} Hz from {len(reports)} file(s), {msgs:,} messages "
          f"in {dt:.1f} s")
    print(f"  at {catalog.path(ref)}")
    print(f"  next: rwmu-data info {ref}")


def cmd_collect(args) -> None:
    from rwmu_data.ingest import IngestConfig
    from rwmu_data.mix import parse_budget
    from rwmu_data.profile import load_profile
    from rwmu_rl.behaviour.tiers import tier_policies
    from rwmu_rl.collect.collect import CollectConfig, collect

    policies = [str(p) for p in args.policy] or tier_policies(args.tier, args.tiers_from, task=args.task)
    config = CollectConfig(task=args.task, tier=args.tier, domain=args.domain,
                           transitions=parse_budget(args.transitions), policies=policies, num_envs=args.num_envs,
                           deterministic=args.deterministic, randomize=args.randomize, seed=args.seed,
                           min_frames=args.min_frames, action_noise=args.action_noise,
                           noise_correlation=args.noise_correlation, failure_rule=args.failure_rule)
    t0 = time.perf_counter()

    def progress(done: int, total: int) -> None:
        print(f"  {done / total:4.0%}  {fmt_count(done)} of {fmt_count(total)} transitions, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)

    rep = collect(config, args.out, progress)
    print(f"recorded {rep.transitions:,} transitions in {rep.episodes} episodes ({rep.failures} failures), "
          f"{rep.messages:,} messages in {len(rep.files)} files under {args.out} in {rep.seconds:.0f} s")
    if args.ingest:
        _ingest(rep.files, load_profile(TASKS[args.task].profile), args.domain, args.ingest, args.catalog,
                config.labelled_tier, IngestConfig(min_frames=args.min_frames))


def cmd_export(args) -> None:
    from rwmu_data.catalog import Catalog
    from rwmu_rl.offline.export import export_transitions

    t = time.perf_counter()
    meta = export_transitions(Catalog(args.catalog), args.dataset, args.out)
    print(f"wrote {args.out}: {meta['transitions']:,} transitions of {meta['episodes']} episodes from "
          f"{meta['dataset']} ({meta['task']} rewards) in {time.perf_counter() - t:.1f} s")
    print(f"  actions: {meta['action_units']}; rewards: {meta['reward_units']}")


def cmd_reward(args) -> None:
    from rwmu_data.catalog import Catalog
    from rwmu_rl.offline.reward_column import add_rewards

    catalog = Catalog(args.catalog)
    t = time.perf_counter()
    with writing_under(catalog.root):
        ref, settings = add_rewards(catalog, args.dataset, args.name)
    lin = catalog.lineage(ref)
    print(f"created {ref}: {lin['frames']:,} frames of {catalog.resolve(args.dataset)} with next.reward "
          f"({settings['task']} rewards, dt {settings['dt_s']} s) in {time.perf_counter() - t:.1f} s")
    print(f"  at {catalog.path(ref)}")


def cmd_inspect(args) -> None:
    from rwmu_data.inspect_mcap import format_inspection, inspect_mcap

    insp = inspect_mcap(args.file)
    print(json.dumps(insp.to_json(), indent=2) if args.json else format_inspection(insp))


def cmd_profiles(args) -> None:
    from cli.data_report import format_profile, format_profile_table
    from rwmu_data.profile import builtin_profiles, load_profile

    if not args.profile:
        print(format_profile_table({name: load_profile(name) for name in builtin_profiles()}))
        return
    print(format_profile(load_profile(args.profile)))


def cmd_list(args) -> None:
    from cli.data_report import format_listing
    from rwmu_data.catalog import Catalog
    from rwmu_data.catalog_listing import list_versions

    catalog = Catalog(args.catalog)
    rows = list_versions(catalog)
    print(json.dumps(rows, indent=2) if args.json else format_listing(catalog.root, rows))


def cmd_info(args) -> None:
    from cli.data_report import format_info
    from rwmu_data.catalog import Catalog

    info = Catalog(args.catalog).info(args.dataset)
    print(json.dumps(info, indent=2) if args.json else format_info(info))


def cmd_validate(args) -> int:
    from rwmu_data.catalog import Catalog

    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    problems = catalog.validate(ref)
    if problems:
        print(f"{ref}: INVALID")
        for p in problems:
            print(f"  - {p}")
        return 1
    lin = catalog.lineage(ref)
    print(f"{ref}: valid ({lin['frames']:,} frames, {lin['episodes']} episodes, content hash {lin['content_hash'][:16]})")
    return 0


def cmd_mix(args) -> None:
    from rwmu_data.catalog import Catalog
    from rwmu_data.mix import MixConfig, default_mix_name, make_budgets, mix

    catalog = Catalog(args.catalog)
    budgets = make_budgets(catalog, sim=args.sim, real=args.real, sim_from=args.sim_from, real_from=args.real_from,
                           tiers=args.tier, sources=args.from_, profile=args.profile)
    name = default_mix_name(catalog, budgets) if args.name is None else args.name
    t = time.perf_counter()
    print(f"mixing into {name}: reading {len({s for b in budgets for s in b.sources})} source(s)", flush=True)

    def progress(done: int, total: int) -> None:
        print(f"  {done / total:4.0%}  {done} of {total} episodes written, {time.perf_counter() - t:.0f} s", flush=True)

    with writing_under(catalog.root / name):
        result = mix(catalog, MixConfig(name=name, budgets=budgets, seed=args.seed), progress)
    for b in budgets:
        print(f"  {b.label}: {result.taken[b.label]:,} frames in {result.episodes[b.label]} episodes "
              f"from {', '.join(str(catalog.resolve(s)) for s in b.sources)}")
    for line in result.trimmed:
        print(f"  {line}")
    print(f"created {result.ref} in {time.perf_counter() - t:.1f} s at {catalog.path(result.ref)}")


COMMANDS = {"demo": cmd_demo, "export": cmd_export, "collect": cmd_collect, "ingest": cmd_ingest, "inspect": cmd_inspect, "profiles": cmd_profiles,
            "list": cmd_list, "info": cmd_info, "validate": cmd_validate, "mix": cmd_mix, "reward": cmd_reward}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: COMMANDS[args.command](args))


if __name__ == "__main__":
    sys.exit(main())

