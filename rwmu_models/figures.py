"""The world-model evaluation figure, in the style of rwm-u.tex Figure 3 (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rwmu_data.files import atomic_write

FIGURE = {
    "left": "one panel per shown dimension: truth solid, prediction dashed from the end of the history "
            "(grey line), +-2 std of the head means shaded",
    "right": "`all` group vs prediction step: error, epistemic and aleatoric uncertainty (log scale), in the model's "
             "uncertainty definition; noise-free solid, each history-noise level fainter",
}


def write_figure(report: dict[str, Any], path: str | Path) -> None:
    """Draw the report's example rollout and its uncertainty-vs-error curves into a PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ex = report["example"]
    truth, pred, band = (np.asarray(ex[k], float) for k in ("truth", "pred", "band"))
    m, k = ex["history"], truth.shape[1]
    dt = 1.0 / report.get("fps", 50)
    t_all, t_pred = np.arange(len(truth)) * dt, np.arange(m, len(truth)) * dt
    fig = plt.figure(figsize=(13, 2.1 * k + 0.6), dpi=90)
    grid = fig.add_gridspec(k, 2, width_ratios=(1.4, 1.0))
    for j in range(k):
        ax = fig.add_subplot(grid[j, 0])
        ax.plot(t_all, truth[:, j], color="black", lw=1.4, label="truth")
        ax.plot(t_pred, pred[:, j], "--", color="tab:blue", lw=1.4, label="prediction")
        ax.fill_between(t_pred, pred[:, j] - band[:, j], pred[:, j] + band[:, j], color="tab:blue", alpha=0.2,
                        label="+-2 std of heads")
        ax.axvline(m * dt, color="grey", lw=0.8)
        unit = (ex.get("units") or [None] * k)[j]
        ax.set_ylabel(ex["dims"][j] + (f" ({unit})" if unit else ""), fontsize=8)
        if j == 0:
            ax.legend(fontsize=7, loc="upper right")
            ax.set_title(f"episode {ex.get('episode')}, frame {ex.get('start_frame')}: {m} history steps, then "
                         "open loop", fontsize=9)
        if j == k - 1:
            ax.set_xlabel("time (s)")
    ax = fig.add_subplot(grid[:, 1])
    clean = report["results"][0]
    steps = np.asarray(report["steps"], float)
    levels = report["results"]
    for i, res in enumerate(levels):
        alpha = 1.0 if i == 0 else 0.25 + 0.5 * (len(levels) - i) / len(levels)
        for key, color in (("error", "grey"), ("epistemic", "tab:red"), ("aleatoric", "tab:blue")):
            y = np.asarray([np.nan if v is None else v for v in res[key]["all"]], float)
            label = key if i == 0 else (f"history noise {res['noise_std']:g}" if key == "error" else None)
            ax.semilogy(steps, np.maximum(y, 1e-12), color=color, alpha=alpha, lw=1.6 if i == 0 else 1.0,
                        ls="-" if i == 0 else "--", label=label)
    u = report.get("uncertainty") or {}
    if u:
        stat = {"std": "|error|, std of head means, predicted std", "var": "error^2, variance of head means, "
                "predicted variance"}[u.get("stat", "var")]
        ax.set_ylabel(f"{stat}\n({u.get('space', 'normalized')} units, {u.get('reduce', 'mean')} over dims)",
                      fontsize=8)
    corr = clean.get("correlation", {}).get("all", {})
    ax.set_title(f"error and uncertainty vs horizon (Pearson {corr.get('pearson', float('nan')):.2f}, "
                 f"Spearman {corr.get('spearman', float('nan')):.2f})", fontsize=9)
    ax.set_xlabel("prediction step")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)
