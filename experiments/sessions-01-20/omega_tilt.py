"""Do a world model's gravity and its angular velocity agree open loop? Along each policy's true trajectory on
real (64 envs), the base tilt |g_xy| at steps 10-40 after 8 true frames: true / the true angular velocity
integrated from the true start (a check of the kinematics) / the model's gravity output open loop under the true
actions / the model's own open-loop angular velocity integrated (``rotate_gravity``, what ``--gravity integrated``
imagines). A model whose rates turn the base while its gravity stays level cannot see a slow fall.

    python experiments/sessions-01-20/omega_tilt.py --world-model A.pt B.pt --policy BC.pt GAIT.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from true_trajectories import Recorder

from rwmu_data.profile import load_profile
from rwmu_models.checkpoint import load_world_model
from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.imagination.tasks import rotate_gravity

DT, HISTORY, AT = 0.02, 8, (10, 20, 30, 40)
ANG_VEL, GRAVITY = slice(3, 6), slice(6, 9)  # anymal_d's observation.state layout


def integrate(g0: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    """Gravity (n, T, 3) after each of T steps from ``g0`` (n, 3), turned by the mean of consecutive rates of
    ``omega`` (n, T + 1, 3), as the imagination env does."""
    out, g = [], g0
    for k in range(omega.shape[1] - 1):
        g = rotate_gravity(g, 0.5 * (omega[:, k] + omega[:, k + 1]), DT)
        out.append(g)
    return torch.stack(out, 1)


def tilt(g: torch.Tensor) -> torch.Tensor:
    return g[..., 0:2].norm(dim=-1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world-model", nargs="+", required=True)
    p.add_argument("--policy", nargs="+", required=True)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    profile, h, last = load_profile("anymal_d"), HISTORY, AT[-1]
    print("|g_xy|: true / true omega integrated / model gravity open loop / model omega open loop integrated")
    for path in args.policy:
        rec = Recorder(profile)
        evaluate_policy(path, "real", 64, steps=h + last + 1, observer=rec)
        s, a = torch.stack(rec.states, 1)[:, :-1], torch.stack(rec.targets, 1)[:, 1:]
        ok = torch.stack(rec.alive, 1)[:, 1:].cumprod(1).bool()
        g0 = s[:, h - 1, GRAVITY]
        true_int = integrate(g0, s[:, h - 1:h + last, ANG_VEL])  # [:, t - 1] is frame h + t - 1
        for wm in args.world_model:
            model, _ = load_world_model(wm)
            model.eval()
            with torch.no_grad():
                out = model.rollout(s[:, :h], a[:, :h], a[:, h:h + last - 1])["state"]
            model_int = integrate(g0, torch.cat([s[:, h - 1:h, ANG_VEL], out[:, :, ANG_VEL]], 1))
            cells = []
            for t in AT:
                m = ok[:, h + t - 1]
                if m.sum() < 4:
                    cells.append("(fallen)")
                    continue
                cells.append("/".join(f"{tilt(x)[m].mean():.2f}" for x in (
                    s[:, h + t - 1, GRAVITY], true_int[:, t - 1], out[:, t - 1, GRAVITY], model_int[:, t - 1])))
            print(f"{path[-40:]:40s} {wm[-30:]:30s} " + "  ".join(f"step {t}: {c}" for t, c in zip(AT, cells)))


if __name__ == "__main__":
    main()
