"""Does the world model see the data's own falls coming, open loop? On the dataset's failed episodes.

For every failed episode that ends tilted (|g_xy| > 0.3 on its failure frame), the model is warmed up on the
``--history`` logged frames that end ``--horizon`` steps before the failure, then rolled out open loop under the
logged actions to the failure frame (``WorldModel.rollout``, ensemble mean, and each head on its own trajectory).
Printed: the true tilt |g_xy| against the predicted one (mean, and the most tilted head) along the way, and the
termination head's probability on the failure frame. A model right one step ahead but flat open loop cannot
make an imagined gait fall, so PPO never pays for it.

Then where the tilt is lost: projected gravity follows the base's angular velocity (dg/dt = -w x g in the body
frame), so integrating the true w from the last history frame reproduces the true tilt, and integrating the
model's own predicted w shows whether its w carries the fall's steady rotation. Printed with the mean over the
horizon of w_xy (roll and pitch rate), true against predicted: a model whose w only oscillates loses the drift.

    python experiments/sessions-01-20/open_loop_falls.py --dataset anymal-mix-rand@v1 --world-model A.pt B.pt
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rwmu_data.catalog import Catalog
from rwmu_models.checkpoint import load_world_model


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", required=True)
    p.add_argument("--catalog")
    p.add_argument("--world-model", nargs="+", required=True)
    p.add_argument("--history", type=int, default=32)
    p.add_argument("--horizon", type=int, default=40)
    p.add_argument("--episodes", type=int, default=256, help="failed episodes used (the first ones)")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    catalog = Catalog(args.catalog)
    frames = catalog.frames(catalog.resolve(args.dataset))
    cols = frames.columns
    state, action, done = (np.asarray(cols[k]) for k in ("observation.state", "action", "next.done"))
    m, h = args.history, args.horizon
    starts = np.array([hi - (m + h) for lo, hi in frames.episode_bounds() if hi - lo >= m + h and done[hi - 1]
                       and np.linalg.norm(state[hi - 1, 6:8]) > 0.3][:args.episodes])
    if not len(starts):
        p.error(f"{args.dataset} has no failed episode of {m + h} frames that ends tilted")
    rows = starts[:, None] + np.arange(m + h)
    s, a = torch.tensor(state[rows]), torch.tensor(action[rows])
    marks = [t for t in (1, 10, 20, 30, 40, h) if t <= h]
    marks = sorted(set(marks))
    print(f"{len(starts)} failed episodes; |g_xy| true / open-loop mean / most tilted head, steps after the history")
    print(f"{'world model':44s}" + "".join(f"{f'step {t}':>19s}" for t in marks) + f"{'p(fail) at fall':>16s}")

    def tilt(x: torch.Tensor) -> torch.Tensor:
        return x[..., 6:8].norm(dim=-1)

    def integrated(w: torch.Tensor) -> torch.Tensor:
        """Gravity from the last history frame on, rotated by the angular velocities w (n, T, 3): (n, T, 3)."""
        g, out = s[:, m - 1, 6:9], []
        for t in range(w.shape[1]):
            g = g - dt * torch.cross(w[:, t], g, dim=-1)
            out.append(g := g / g.norm(dim=-1, keepdim=True))
        return torch.stack(out, 1)

    dt = 1.0 / catalog.info(args.dataset)["fps"]
    rows_kin = []

    for path in args.world_model:
        model, _ = load_world_model(path)
        model.eval()
        with torch.no_grad():
            out = model.rollout(s[:, :m], a[:, :m], a[:, m:m + h - 1])
        cells = [f"{tilt(s[:, m + t - 1]).mean():.2f}/{tilt(out['state'][:, t - 1]).mean():.2f}/"
                 f"{tilt(out['head_states'][:, :, t - 1]).amax(0).mean():.2f}" for t in marks]
        print(f"{path[-44:]:44s}" + "".join(f"{c:>19s}" for c in cells) + f"{out['termination'][:, -1].mean():16.2f}")
        w_pred = torch.cat([s[:, m - 1:m, 3:6], out["state"][:, :-1, 3:6]], 1)  # w of the frame each step starts on
        rows_kin.append((path, integrated(w_pred), out["state"][:, :, 3:5].mean(1).norm(dim=-1).mean()))
    true_kin = integrated(s[:, m - 1:m + h - 1, 3:6])
    print(f"\ntilt from integrating w (dg/dt = -w x g): {'true w':>10s} " +
          " ".join(f"{true_kin[:, t - 1, :2].norm(dim=-1).mean():.2f}" for t in marks) +
          f"; mean w_xy over the horizon {s[:, m:, 3:5].mean(1).norm(dim=-1).mean():.2f} rad/s")
    for path, kin, w_mean in rows_kin:
        print(f"  {path[-44:]:44s} model w  " + " ".join(f"{kin[:, t - 1, :2].norm(dim=-1).mean():.2f}" for t in marks) +
              f"; mean w_xy {w_mean:.2f} rad/s")


if __name__ == "__main__":
    main()
