"""``rwmu-eval``: evaluate policies in MuJoCo (sim and real dynamics) and world models on datasets."""

from cli.common import not_yet

main = not_yet("rwmu-eval", "Evaluate a policy in MuJoCo or a world model on a dataset",
               "the robots and world-model issues deliver `rwmu-eval policy` and `rwmu-eval world-model`")
