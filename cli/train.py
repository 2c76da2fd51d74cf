"""``rwmu-train``: world models (RWM / RWM-U) and policies (MOPO-PPO in imagination)."""

from cli.common import not_yet

main = not_yet("rwmu-train", "Train an RWM/RWM-U world model on a dataset, or a policy in imagination",
               "the world-model and MOPO-PPO issues deliver `rwmu-train world-model` and `rwmu-train policy`")
