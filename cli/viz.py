"""``rwmu-viz``: rerun recordings of datasets, world-model rollouts and imagined episodes."""

from cli.common import not_yet

main = not_yet("rwmu-viz", "Show datasets, world-model rollouts and imagined episodes in rerun",
               "the rerun issue delivers `rwmu-viz dataset|rollout|imagine`")
