"""``rwmu-viz``: rerun recordings of datasets, world-model rollouts and imagined episodes."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from cli.common import add_catalog_arg, finite_numbers, interrupt_handled, port, run_main, seed
from cli.imagination_args import LAMBDA_RULE, add_lambda_arg
from rwmu_data.errors import RwmuError

EPILOG = """examples:
  rwmu-viz dataset anymal-real@v1 --episode 3                       # opens the viewer
  rwmu-viz rollout --world-model runs/wm/best.pt --dataset anymal-real@v1 --episode 3 --save rollout.rrd
  rwmu-viz imagine --policy runs/pol/policy.pt --world-model runs/wm/best.pt --serve --port 9877

Without --save or --serve the viewer opens on a local gRPC server (127.0.0.1); --save writes an .rrd
(headless; open it later with `rerun FILE.rrd`); --serve only serves, for `rerun rerun+http://127.0.0.1:PORT/proxy`.
"""


def _add_output(p: argparse.ArgumentParser) -> None:
    out = p.add_mutually_exclusive_group()
    out.add_argument("--save", type=Path, metavar="FILE.rrd", help="write the recording to a file, headless")
    out.add_argument("--serve", action="store_true", help="serve on 127.0.0.1 for a viewer to connect, until Ctrl-C")
    p.add_argument("--port", type=port, default=9876, help="gRPC port of the served recording (default: %(default)s)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-viz", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_catalog_arg(p, top=True)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    ds = sub.add_parser("dataset", help="one episode: every feature over time, its sync report, the robot in 3D",
                        description="Every feature of an episode as time series named as the profile names them "
                                    "(grouped by segment), the sync report, and the robot in 3D (quadruped, "
                                    "humanoid or arm, by the dataset's profile) from the logged joint positions and, "
                                    "for a legged robot, the base orientation implied by projected gravity (zero "
                                    "yaw, standing height: the dataset holds no base pose).")
    ds.add_argument("dataset", metavar="NAME@vN", help="dataset version in the catalog")
    ds.add_argument("--episode", type=int, default=0, metavar="K", help="episode index (default: %(default)s)")
    add_catalog_arg(ds)
    _add_output(ds)
    ro = sub.add_parser("rollout", help="a world model's autoregressive prediction against an episode",
                        description="Teacher-force --history logged frames from --start, then predict --horizon "
                                    "frames from the model's own outputs under the logged actions. Per state "
                                    "dimension: truth, prediction, each head's mean, the ensemble spread and the "
                                    "aleatoric std; epistemic and aleatoric uncertainty and the error over time; "
                                    "a ghost robot for the prediction next to the logged one.")
    ro.add_argument("--world-model", required=True, type=Path, metavar="CKPT", help="world-model checkpoint")
    ro.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version in the catalog")
    ro.add_argument("--episode", type=int, default=0, metavar="K", help="episode index (default: %(default)s)")
    ro.add_argument("--start", type=int, default=0, help="first history frame in the episode (default: %(default)s)")
    ro.add_argument("--history", type=int, default=32, help="M, logged history frames (default: %(default)s)")
    ro.add_argument("--horizon", type=int, default=200,
                    help="predicted frames, cut to the episode's end (default: %(default)s)")
    add_catalog_arg(ro)
    _add_output(ro)
    im = sub.add_parser("imagine", help="a few imagined episodes of a policy in a world model",
                        description="Run the policy's mean action in the imagination environment (one env per "
                                    "episode, each followed until it first ends): states, actions (joint targets), "
                                    "command, each reward term, the uncertainty penalty and the uncertainty.")
    im.add_argument("--policy", required=True, type=Path, metavar="CKPT", help="policy checkpoint (.pt)")
    im.add_argument("--world-model", required=True, type=Path, metavar="CKPT", help="world-model checkpoint")
    im.add_argument("--dataset", metavar="NAME@vN",
                    help="start histories (default: the policy's imagination dataset, else the world model's)")
    im.add_argument("--episodes", type=int, default=4, help="imagined episodes (default: %(default)s)")
    im.add_argument("--steps", type=int, default=500, help="at most this many steps each (default: %(default)s)")
    im.add_argument("--history", type=int, default=32, help="M, start-history frames (default: %(default)s)")
    add_lambda_arg(im, "the policy's own, from its checkpoint's imagination settings; else `rwmu-train policy`'s "
                       f"for its default --algo: {LAMBDA_RULE}", "--penalty-lambda",
                   scale="the world model's uncertainty definition")
    im.add_argument("--seed", type=seed, default=0, help="seed of starts and commands (default: %(default)s)")
    add_catalog_arg(im)
    _add_output(im)
    return finite_numbers(p)


def cmd_dataset(args) -> None:
    from rwmu_data.catalog import Catalog

    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    frames, profile = catalog.frames(ref), catalog.profile(ref)
    episode = _episode(frames, args.episode, ref)
    import rwmu_viz as vl

    rec, url = vl.open_recording("dataset", save=args.save, port=args.port)
    rec.send_blueprint(vl.log_dataset(rec, episode, profile, f"{ref} episode {args.episode}"))
    return _finish(rec, url, args)


def cmd_rollout(args) -> None:
    from rwmu_data.catalog import Catalog
    from rwmu_models.checkpoint import load_world_model

    model, _ = load_world_model(args.world_model)
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    episode = _episode(catalog.frames(ref), args.episode, ref)
    import rwmu_viz as vl

    roll = vl.rollout_episode(model, episode, start=args.start, history=args.history, horizon=args.horizon)
    rec, url = vl.open_recording("rollout", save=args.save, port=args.port)
    title = f"{args.world_model.name} on {ref} episode {args.episode}"
    rec.send_blueprint(vl.log_rollout(rec, roll, catalog.profile(ref), model.state_std.numpy(), title))
    return _finish(rec, url, args)


def cmd_imagine(args) -> None:
    from rwmu_models.checkpoint import load_checkpoint
    from rwmu_rl.behaviour.ppo import load_policy
    from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv

    policy = load_policy(args.policy)
    trained = policy.meta.get("imagination") or {}
    dataset = args.dataset or trained.get("dataset") or \
        (load_checkpoint(args.world_model).get("lineage") or {}).get("dataset")
    if not dataset:
        raise RwmuError("no dataset to draw start histories from: pass --dataset NAME@vN")
    catalog = args.catalog if args.catalog or args.dataset else trained.get("catalog")
    env = ImaginationEnv(ImaginationConfig(
        world_model=str(args.world_model), dataset=dataset, catalog=str(catalog) if catalog else None,
        num_envs=args.episodes, history=args.history, max_episode_length=args.steps,
        penalty_lambda=imagine_lambda(args.penalty_lambda, trained), seed=args.seed))
    import rwmu_viz as vl

    im = vl.imagine(env, policy, args.steps)
    rec, url = vl.open_recording("imagine", save=args.save, port=args.port)
    title = f"{args.policy.name} in {args.world_model.name} from {env.dataset_ref}"
    rec.send_blueprint(vl.log_imagined(rec, im, env.profile, title))
    return _finish(rec, url, args)


def imagine_lambda(given: float | None, trained: dict) -> float:
    """``--lambda``: the one given, else the policy's own (``trained``, its checkpoint's imagination settings), else
    ``rwmu-train policy``'s default for its default learner."""
    from rwmu_rl.policy_training import PolicyTrainConfig, default_lambda

    if given is not None:
        return given
    if trained.get("penalty_lambda") is not None:
        return float(trained["penalty_lambda"])
    return default_lambda(PolicyTrainConfig.algo)


def _episode(frames, k: int, ref):
    n = len(frames.episode_bounds())
    if not 0 <= k < n:
        raise RwmuError(f"{ref} has {n} episode(s) (0..{n - 1}); --episode {k} is not one of them")
    return frames.episode(k)


def _check_viewer(args) -> None:
    """Fail before the work when the viewer cannot open: no display on Linux and neither --save nor --serve."""
    has_display = any(os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY"))
    if not (args.save or args.serve or has_display or sys.platform in ("darwin", "win32")):
        raise RwmuError("no display to open the rerun viewer on (DISPLAY and WAYLAND_DISPLAY are unset): "
                        "use --save FILE.rrd and open it elsewhere with `rerun FILE.rrd`, or --serve")


def _finish(rec, url: str | None, args) -> None:
    """Close a saved recording, or keep serving it: until Ctrl-C with --serve, else until the viewer closes."""
    if url is None:
        rec.flush()
        rec.disconnect()
        print(f"saved {args.save} (open it with `rerun {args.save}`)")
        return
    print(f"serving on {url}")
    try:
        if args.serve:
            print(f"connect with `rerun {url}`; Ctrl-C stops")
            while True:
                time.sleep(1.0)
        else:
            # The viewer's own gRPC server also stays on 127.0.0.1; --new: a fresh viewer on a free port.
            done = subprocess.run([sys.executable, "-m", "rerun_cli", "--bind", "127.0.0.1", "--new", url], check=False)
            if done.returncode != 0:
                raise RwmuError(f"the rerun viewer exited with code {done.returncode}; without a display use "
                                "--save FILE.rrd (open it elsewhere) or --serve")
    except KeyboardInterrupt:  # the way to stop serving: exit 0
        interrupt_handled()
        print("stopped serving")
    finally:
        rec.disconnect()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = {"dataset": cmd_dataset, "rollout": cmd_rollout, "imagine": cmd_imagine}[args.command]

    def run() -> None:
        _check_viewer(args)
        command(args)

    return run_main(run)


if __name__ == "__main__":
    sys.exit(main())
