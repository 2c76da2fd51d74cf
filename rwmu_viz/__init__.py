"""Rerun recordings for ``rwmu-viz`` and ``rwmu-eval policy --rrd``: a dataset episode (:mod:`.dataset`), a
world-model rollout against the log (:mod:`.rollout`), imagined policy episodes (:mod:`.imagined`) and a policy's
episodes on the true MuJoCo dynamics (:mod:`.true_episodes`), over shared stream and layout helpers
(:mod:`.recording`) and the robot drawn in 3D (:mod:`.robots`). The only package of rwmu that imports rerun, and it
does so on import: the CLI imports it inside the commands that record, so ``--help`` and the rest stay free of it.
It sits between ``rwmu_rl`` and ``cli`` in the one-way import order. Each ``log_*`` function returns the command's
default layout (a blueprint) for ``RecordingStream.send_blueprint``.
"""

from rwmu_viz.dataset import log_dataset, sync_markdown
from rwmu_viz.imagined import Imagined, imagine, log_imagined
from rwmu_viz.recording import Group, feature_groups, open_recording
from rwmu_viz.robots import RobotPoser, base_quat_from_gravity, log_target
from rwmu_viz.rollout import Rollout, log_rollout, rollout_episode
from rwmu_viz.true_episodes import TrueEpisodeRecorder, log_true_episodes

__all__ = ["Group", "Imagined", "RobotPoser", "Rollout", "TrueEpisodeRecorder", "base_quat_from_gravity",
           "feature_groups", "imagine", "log_dataset", "log_imagined", "log_rollout", "log_target", "log_true_episodes",
           "open_recording", "rollout_episode", "sync_markdown"]
