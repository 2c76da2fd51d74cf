"""The one latency buffer of the robot envs, against hand-computed delays."""

import numpy as np

from rwmu_rl.envs.domain_env import LatencyBuffer


def test_each_env_gets_the_targets_sent_its_latency_steps_ago():
    buf = LatencyBuffer(num_envs=3, num_joints=2, max_latency_steps=2)
    buf.steps[:] = [0, 1, 2]
    buf.hold(np.arange(3), np.array([-1.0, -1.0]))  # a reset: the default pose, as if sent forever
    applied = [buf.send(np.full((3, 2), float(t))) for t in range(4)]
    # Env 0 acts on this step's target, env 1 on the last step's, env 2 on the one before; the held pose fills in.
    assert [a[:, 0].tolist() for a in applied] == [[0, -1, -1], [1, 0, -1], [2, 1, 0], [3, 2, 1]]
    buf.hold(np.array([1]), np.array([5.0, 5.0]))  # resetting env 1 leaves the others' history alone
    assert buf.send(np.full((3, 2), 4.0))[:, 0].tolist() == [4, 5, 2]
