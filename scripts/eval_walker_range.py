"""Score a g1-velocity policy as `rwmu-eval policy` does (rwmu_rl.behaviour.evaluate, 32 episodes of 20 s), with
commands drawn from a narrower box than the task's U[-1, 1]^3: the range the walking controller walks.

    python scripts/eval_walker_range.py POLICY DOMAIN VX VY WZ
"""
import json
import sys

from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.envs import velocity_env
from rwmu_rl.tasks.velocity.config import CommandConfig

policy, domain, vx, vy, wz = sys.argv[1], sys.argv[2], *map(float, sys.argv[3:6])
full = velocity_env.g1_world_config


def narrow(*args, **kwargs):
    world = full(*args, **kwargs)
    world.task.commands = CommandConfig(lin_vel_x_range=(-vx, vx), lin_vel_y_range=(-vy, vy), ang_vel_z_range=(-wz, wz))
    return world


velocity_env.g1_world_config = narrow  # evaluate_policy resolves the task's world function at call time
score = evaluate_policy(policy, domain, episodes=32)
print(score.describe(), f"(commands |c_x| <= {vx}, |c_y| <= {vy}, |c_yaw| <= {wz})")
print(json.dumps(vars(score)))
