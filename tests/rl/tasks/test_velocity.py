"""Velocity task: every term against values worked out by hand, terminations, commands, observations."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from rwmu_data.errors import RwmuError
from rwmu_data.profile import load_profile
from rwmu_rl.tasks.state import RobotState, split_features
from rwmu_rl.tasks.velocity import (
    CommandConfig,
    RewardTimers,
    RewardWeights,
    SafeCommandConfig,
    TaskError,
    VelocityTaskConfig,
    command_toward_origin,
    compute_rewards,
    compute_terminations,
    integrate_command,
    observation_dim,
    observation_slices,
    policy_observation,
    sample_commands,
    sample_resample_steps,
    sample_safe_commands,
    update_air_time,
    update_commands,
)
from rwmu_rl.tasks.velocity import rewards as R

ANYMAL = VelocityTaskConfig.anymal_d()


def make_state(num_envs: int = 1, num_joints: int = 12, num_contacts: int = 8, **fields) -> RobotState:
    """An upright robot at rest (gravity (0, 0, -1), everything else 0); ``fields`` override rows."""
    state = RobotState(
        base_lin_vel_b=torch.zeros(num_envs, 3),
        base_ang_vel_b=torch.zeros(num_envs, 3),
        projected_gravity_b=torch.tensor([[0.0, 0.0, -1.0]]).repeat(num_envs, 1),
        joint_pos=torch.zeros(num_envs, num_joints),
        joint_vel=torch.zeros(num_envs, num_joints),
        joint_torque=torch.zeros(num_envs, num_joints),
        contacts=torch.zeros(num_envs, num_contacts),
    )
    for name, value in fields.items():
        setattr(state, name, torch.as_tensor(value, dtype=torch.float32).reshape(num_envs, -1))
    return state


def only(weight_name: str, value: float = 1.0, **overrides) -> VelocityTaskConfig:
    """ANYmal config with a single non-zero weight."""
    weights = RewardWeights(**{f.name: 0.0 for f in dataclasses.fields(RewardWeights)})
    setattr(weights, weight_name, value)
    return VelocityTaskConfig.anymal_d(weights=weights, **overrides)


# ---------------------------------------------------------------------------------------------- config


def test_presets_match_paper_weight_table():
    # rwm-u.tex Table "Reward weights": columns ANYmal D / Unitree G1.
    anymal = {"track_lin_vel_xy": 1.0, "track_ang_vel_z": 0.5, "lin_vel_z": -2.0, "ang_vel_xy": -0.05,
              "joint_torque": -2.5e-5, "joint_acc": -2.5e-7, "action_rate": -0.01, "feet_air_time": 0.5,
              "undesired_contacts": -1.0, "flat_orientation": -5.0, "foot_clearance": 0.0, "joint_deviation": 0.0}
    g1 = {**anymal, "action_rate": -0.05, "feet_air_time": 0.0, "foot_clearance": 1.0, "joint_deviation": -1.0}
    assert dict(VelocityTaskConfig.anymal_d().weights.items()) == anymal
    assert dict(VelocityTaskConfig.unitree_g1().weights.items()) == g1
    cfg = VelocityTaskConfig()
    # sigma^2 = 0.25 (legged_gym's tracking_sigma, Isaac Lab std sqrt(0.25)), see the config docstring.
    assert (cfg.tracking_sigma_lin_vel, cfg.tracking_sigma_ang_vel, cfg.dt_s) == (0.5, 0.5, 0.02)
    assert cfg.scale_rewards_by_dt and cfg.episode_length_s == pytest.approx(20.0)
    assert cfg.commands.lin_vel_x_range == cfg.commands.ang_vel_z_range == (-1.0, 1.0)
    assert cfg.commands.standing_share == 0.02 and cfg.commands.resample_interval_steps == (100, 120)


@pytest.mark.parametrize("preset", [VelocityTaskConfig.anymal_d, VelocityTaskConfig.unitree_g1])
def test_presets_match_profile_layouts(preset):
    cfg = preset()
    profile = load_profile(cfg.robot)
    contact_names = [n for n in profile.features["observation.privileged"].names if n.startswith("contact.")]
    assert [f"contact.{b}" for b in cfg.contact_bodies] == contact_names
    assert cfg.num_joints == len(profile.joints)


def test_anymal_contact_groups():
    # Profile order: thigh LF, RF, LH, RH (0-3), then foot LF, RF, LH, RH (4-7).
    assert ANYMAL.undesired_contact_ids == [0, 1, 2, 3]
    assert ANYMAL.termination_contact_ids == []  # the paper's task: a thigh contact is a penalty, not a failure
    assert ANYMAL.foot_ids == [4, 5, 6, 7]
    assert ANYMAL.failure_rule == "paper"
    legacy = ANYMAL.with_failure_rule("thigh")
    assert legacy.termination_contact_ids == [0, 1, 2, 3] and legacy.failure_rule == "thigh"
    assert legacy.with_failure_rule("paper") == ANYMAL


def test_failure_rule_refuses_unknown_rules_and_the_humanoid_thighs():
    with pytest.raises(TaskError, match="`failure_rule` must be one of paper, thigh, got 'knee'"):
        ANYMAL.with_failure_rule("knee")
    g1 = VelocityTaskConfig.unitree_g1()
    with pytest.raises(TaskError, match="lacks; use 'paper'"):
        g1.with_failure_rule("thigh")
    assert g1.with_failure_rule("paper") is g1  # its pelvis and torso stay its failure


@pytest.mark.parametrize("make", [
    lambda: CommandConfig(lin_vel_x_range=(1.0, -1.0)),
    lambda: CommandConfig(standing_share=1.5),
    lambda: CommandConfig(resample_interval_steps=(120, 100)),
    lambda: CommandConfig(resample_interval_steps=(0, 10)),
    lambda: SafeCommandConfig(box_half_extent_m=(0.0, 1.0)),
    lambda: SafeCommandConfig(max_retries=-1),
    lambda: VelocityTaskConfig(dt_s=0.0),
    lambda: VelocityTaskConfig(max_tilt_rad=4.0),
    lambda: VelocityTaskConfig(undesired_contact_bodies=("BASE",)),
    lambda: VelocityTaskConfig(default_joint_pos=()),
])
def test_config_validation(make):
    with pytest.raises(TaskError) as info:
        make()
    assert isinstance(info.value, RwmuError)


# ---------------------------------------------------------------------------------------------- terms


def test_lin_vel_tracking_at_one_sigma_is_exp_minus_one():
    command = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.0]])
    # Errors: (0.25, 0) -> 0.0625; (0.15, 0.2) -> 0.0225 + 0.04 = 0.0625; (0, 0) -> 0.
    # 0.0625 / 0.25^2 = 1 -> exp(-1); 0 -> exp(0) = 1.
    v = torch.tensor([[0.75, 0.0, 9.0], [0.15, -0.2, 0.0], [0.5, 0.5, -3.0]])  # v_z is ignored
    out = R.track_lin_vel_xy_exp(v, command, 0.25)
    torch.testing.assert_close(out, torch.tensor([math.exp(-1), math.exp(-1), 1.0]))


def test_yaw_rate_tracking():
    command = torch.tensor([[0.0, 0.0, 0.5], [3.0, 3.0, -0.25]])
    # (0.5 - 0)^2 / 0.0625 = 4 -> exp(-4); (-0.25 - 0)^2 / 0.0625 = 1 -> exp(-1) (c_xy ignored).
    w = torch.tensor([[7.0, 7.0, 0.0], [0.0, 0.0, 0.0]])
    torch.testing.assert_close(R.track_ang_vel_z_exp(w, command, 0.25), torch.tensor([math.exp(-4), math.exp(-1)]))


def test_quadratic_terms_by_hand():
    # v_z = 0.3 -> 0.09.
    torch.testing.assert_close(R.lin_vel_z_l2(torch.tensor([[5.0, 5.0, 0.3]])), torch.tensor([0.09]))
    # omega = (0.1, -0.2, 5): 0.01 + 0.04 = 0.05 (yaw rate ignored).
    torch.testing.assert_close(R.ang_vel_xy_l2(torch.tensor([[0.1, -0.2, 5.0]])), torch.tensor([0.05]))
    # tau = (1, 2, 3): 1 + 4 + 9 = 14.
    torch.testing.assert_close(R.joint_torque_l2(torch.tensor([[1.0, 2.0, 3.0]])), torch.tensor([14.0]))
    # a - a' = (0.5, 1): 0.25 + 1 = 1.25.
    torch.testing.assert_close(R.action_rate_l2(torch.tensor([[1.0, 0.0]]), torch.tensor([[0.5, -1.0]])),
                               torch.tensor([1.25]))
    # g = (0.1, 0.2, -0.97): 0.01 + 0.04 = 0.05.
    torch.testing.assert_close(R.flat_orientation_l2(torch.tensor([[0.1, 0.2, -0.97]])), torch.tensor([0.05]))
    # q - q0 = (0.5, -0.25, 0): 0.5 + 0.25 = 0.75.
    torch.testing.assert_close(R.joint_deviation_l1(torch.tensor([[1.0, 0.0, 2.0]]), torch.tensor([0.5, 0.25, 2.0])),
                               torch.tensor([0.75]))


def test_joint_acc_reads_velocities_not_positions():
    cfg = only("joint_acc", 1.0, scale_rewards_by_dt=False)
    prev = make_state()
    # Same positions, joint 0 velocity 0 -> 1 rad/s in dt = 0.02 s: acc 50 rad/s^2, squared 2500.
    now = make_state(joint_vel=[1.0] + [0.0] * 11)
    _, terms, _ = compute_rewards(cfg, now, prev, torch.zeros(1, 3), torch.zeros(1, 12), torch.zeros(1, 12), None)
    torch.testing.assert_close(terms["joint_acc"], torch.tensor([2500.0]))
    # Positions move, velocities equal: zero acceleration (a position-based term would give 2500 here).
    moved = make_state(joint_pos=[1.0] + [0.0] * 11)
    _, terms, _ = compute_rewards(cfg, moved, prev, torch.zeros(1, 3), torch.zeros(1, 12), torch.zeros(1, 12), None)
    torch.testing.assert_close(terms["joint_acc"], torch.tensor([0.0]))


def test_air_time_timer_sequence_by_hand():
    dt, threshold = 0.1, 0.25
    command = torch.tensor([[1.0, 0.0, 0.0]])
    contacts = [1, 0, 0, 0, 1, 1]  # one foot: stand, 3 steps in the air, land, stand
    # timer after each step:     0  .1 .2 .3  0  0
    # first contact:             F  F  F  F   T  F   (timer before step 4 is 0.3 > 0)
    # reward at step 4: 0.3 - 0.25 = 0.05; elsewhere 0.
    expected_timer = [0.0, 0.1, 0.2, 0.3, 0.0, 0.0]
    expected_reward = [0.0, 0.0, 0.0, 0.0, 0.05, 0.0]
    air = torch.zeros(1, 1)
    for c, timer, reward in zip(contacts, expected_timer, expected_reward, strict=True):
        contact = torch.tensor([[bool(c)]])
        new_air, first = update_air_time(air, contact, dt)
        r = R.feet_air_time(air, first, command, threshold, 0.1)
        torch.testing.assert_close(new_air, torch.tensor([[timer]]))
        torch.testing.assert_close(r, torch.tensor([reward]))
        air = new_air


def test_feet_air_time_through_compute_rewards():
    cfg = only("feet_air_time", 0.5, scale_rewards_by_dt=False)  # dt = 0.02, threshold 0.5 s
    # Four feet, timers before the step: LF 0.7 s, RF 0.3 s in the air, LH 0.4 s in the air, RH standing.
    timers = RewardTimers(feet_air_time_s=torch.tensor([[0.7, 0.3, 0.4, 0.0]]).repeat(2, 1))
    # LF and RF land, LH stays in the air, RH stays down. Contacts: 4 thighs, then 4 feet.
    contacts = [[0, 0, 0, 0, 1, 1, 0, 1]] * 2
    state = make_state(2, contacts=contacts)
    # Env 0 walks (|c_xy| = 0.5 > 0.1): (0.7 - 0.5) + (0.3 - 0.5) = 0; use weight 0.5 -> 0.
    # Env 1 only turns (|c_xy| = 0 <= 0.1): no air-time reward.
    command = torch.tensor([[0.3, 0.4, 0.0], [0.0, 0.0, 1.0]])
    _, terms, new = compute_rewards(cfg, state, state, command, torch.zeros(2, 12), torch.zeros(2, 12), timers)
    torch.testing.assert_close(terms["feet_air_time"], torch.tensor([0.0, 0.0]))
    # Timers: landed feet 0, LH 0.4 + 0.02 = 0.42, RH 0.
    torch.testing.assert_close(new.feet_air_time_s, torch.tensor([[0.0, 0.0, 0.42, 0.0]] * 2))
    # Only LF lands now (RF stays in the air): 0.7 - 0.5 = 0.2, times 0.5 = 0.1 for the walking env.
    state = make_state(2, contacts=[[0, 0, 0, 0, 1, 0, 0, 1]] * 2)
    _, terms, _ = compute_rewards(cfg, state, state, command, torch.zeros(2, 12), torch.zeros(2, 12), timers)
    torch.testing.assert_close(terms["feet_air_time"], torch.tensor([0.1, 0.0]))
    # Reset zeroes the chosen envs only.
    reset = timers.reset(torch.tensor([True, False]))
    torch.testing.assert_close(reset.feet_air_time_s[0], torch.zeros(4))
    torch.testing.assert_close(reset.feet_air_time_s[1], timers.feet_air_time_s[1])


def test_undesired_contacts_count_thighs_only():
    # Thighs LF, LH touch (2), every foot touches (not counted); probabilities: 0.6 counts, 0.4 does not.
    contacts = torch.tensor([[1.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0],
                             [0.6, 0.4, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]])
    out = R.undesired_contacts(contacts, ANYMAL.undesired_contact_ids, ANYMAL.contact_threshold)
    torch.testing.assert_close(out, torch.tensor([2.0, 1.0]))


def test_foot_clearance_by_hand():
    target, std, k = 0.1, 0.05, 2.0
    # Standing feet (speed 0) are not scored whatever their height: exp(0) = 1.
    # Swinging feet (tanh(2 * 10) = 1 in float32) at heights 0.0 and 0.1: (0.1)^2 + 0 = 0.01 -> exp(-0.01 / 0.05).
    height = torch.tensor([[0.0, 0.3], [0.0, 0.1]])
    speed = torch.tensor([[0.0, 0.0], [10.0, 10.0]])
    torch.testing.assert_close(R.foot_clearance(height, speed, target, std, k), torch.tensor([1.0, math.exp(-0.2)]))


def test_weights_and_dt_scaling_and_terms_sum_to_total():
    state = make_state(2, base_lin_vel_b=[[0.75, 0.0, 0.3], [0.0, 0.0, 0.0]],
                       base_ang_vel_b=[[0.1, -0.2, 0.0], [0.0, 0.0, 0.5]],
                       projected_gravity_b=[[0.1, 0.2, -0.97], [0.0, 0.0, -1.0]],
                       joint_torque=[[1.0, 2.0, 3.0] + [0.0] * 9, [0.0] * 12],
                       contacts=[[1, 0, 0, 0, 1, 1, 1, 1], [0] * 8])
    command = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    action, prev_action = torch.zeros(2, 12), torch.zeros(2, 12)
    action[0, 0] = 1.0
    timers = RewardTimers.zeros(2, 4)
    total, terms, _ = compute_rewards(ANYMAL, state, state, command, action, prev_action, timers)
    # Env 0 by hand, each term weight * raw * dt (dt = 0.02):
    expected0 = {
        "track_lin_vel_xy": 1.0 * math.exp(-0.25) * 0.02,  # error 0.25: 0.0625 / 0.5^2 = 0.25
        "track_ang_vel_z": 0.5 * 1.0 * 0.02,             # yaw error 0
        "lin_vel_z": -2.0 * 0.09 * 0.02,
        "ang_vel_xy": -0.05 * 0.05 * 0.02,
        "joint_torque": -2.5e-5 * 14.0 * 0.02,
        "joint_acc": 0.0,                                # prev_state = state
        "action_rate": -0.01 * 1.0 * 0.02,
        "feet_air_time": 0.0,                            # no foot was in the air
        "undesired_contacts": -1.0 * 1.0 * 0.02,         # LF thigh
        "flat_orientation": -5.0 * 0.05 * 0.02,
    }
    assert set(terms) == set(expected0)  # foot clearance and joint deviation have weight 0 for ANYmal
    for name, value in expected0.items():
        torch.testing.assert_close(terms[name][0], torch.tensor(value), msg=name)
    # Env 1 stands still on a yaw command it tracks exactly: 1 * exp(-0) and 0.5 * exp(-0) -> 1.5 * 0.02 = 0.03.
    torch.testing.assert_close(total[1], torch.tensor(0.03))
    torch.testing.assert_close(total, torch.stack(list(terms.values())).sum(dim=0))
    # Without dt scaling every term is exactly 1 / dt = 50 times larger.
    unscaled = dataclasses.replace(ANYMAL, scale_rewards_by_dt=False)
    total_u, terms_u, _ = compute_rewards(unscaled, state, state, command, action, prev_action, timers)
    for name in terms:
        torch.testing.assert_close(terms_u[name], terms[name] / 0.02, msg=name)
    torch.testing.assert_close(total_u, total / 0.02)


def test_g1_terms_need_foot_inputs_and_skip_air_time():
    cfg = VelocityTaskConfig.unitree_g1()
    state = make_state(2, num_joints=29, num_contacts=26)
    state.joint_pos = torch.tensor(cfg.default_joint_pos).repeat(2, 1)
    args = (cfg, state, state, torch.zeros(2, 3), torch.zeros(2, 29), torch.zeros(2, 29), None)
    with pytest.raises(TaskError, match="foot_height_m"):
        compute_rewards(*args)
    height, speed = torch.full((2, 2), 0.1), torch.ones(2, 2)
    _, terms, timers = compute_rewards(*args, foot_height_m=height, foot_speed_mps=speed)
    assert "feet_air_time" not in terms and timers is None
    # Feet at the target height: clearance exp(0) = 1 -> 1.0 * 1 * 0.02; joints at q0: deviation 0.
    torch.testing.assert_close(terms["foot_clearance"], torch.full((2,), 0.02))
    torch.testing.assert_close(terms["joint_deviation"], torch.zeros(2))


def test_rewards_from_profile_features():
    # The same function scores a state cut from profile features, as the world model produces them.
    profile = load_profile("anymal_d")
    state_vec = torch.zeros(1, 45)
    state_vec[0, 8] = -1.0   # gravity z (3 + 3 + 2)
    state_vec[0, 2] = 0.5    # v_z
    features = {"observation.state": state_vec, "observation.privileged": torch.zeros(1, 8)}
    state = split_features(profile, features)
    _, terms, _ = compute_rewards(ANYMAL, state, state, torch.zeros(1, 3), torch.zeros(1, 12), torch.zeros(1, 12),
                                  RewardTimers.zeros(1, 4))
    torch.testing.assert_close(terms["lin_vel_z"], torch.tensor([-2.0 * 0.25 * 0.02]))


# ---------------------------------------------------------------------------------------------- terminations


def test_tilt_termination_boundary():
    cfg = VelocityTaskConfig.anymal_d(max_tilt_rad=math.pi / 3)  # cos(60 deg) = 0.5: limit at g_z = -0.5
    g = torch.tensor([[0.0, 0.0, -1.0],                      # upright
                      [0.0, math.sqrt(0.75) - 1e-3, -0.501],   # just under 60 deg
                      [0.0, math.sqrt(0.75), -0.499],          # just over 60 deg
                      [0.0, 0.0, 1.0]])                        # upside down
    state = make_state(4, projected_gravity_b=g)
    terminated, truncated, causes = compute_terminations(cfg, state, torch.ones(4, dtype=torch.long))
    assert terminated.tolist() == [False, False, True, True]
    assert causes["bad_orientation"].tolist() == [False, False, True, True]
    assert not truncated.any()


def test_default_tilt_limit_is_70_degrees():
    # 69 deg: g_z = -cos(69 deg) = -0.358 stays; 71 deg: -0.326 > -cos(70 deg) = -0.342 terminates.
    g = torch.tensor([[math.sin(math.radians(a)), 0.0, -math.cos(math.radians(a))] for a in (69.0, 71.0)])
    terminated, _, _ = compute_terminations(ANYMAL, make_state(2, projected_gravity_b=g), torch.ones(2))
    assert terminated.tolist() == [False, True]


@pytest.mark.parametrize("rule, expected", [("paper", [False, False, True, False]),  # base contact only
                                             ("thigh", [False, True, True, False])])  # the thigh too
def test_base_contact_terminates_thighs_per_rule_feet_never(rule, expected):
    contacts = [[0, 0, 0, 0, 1, 1, 1, 1],   # all feet down
                [0, 0, 0, 1, 1, 1, 1, 1],   # RH thigh
                [0, 0, 0, 0, 0, 0, 0, 0],   # airborne, base contact flag below
                [0, 0, 0.4, 0, 0, 0, 0, 0]]  # thigh probability under 0.5
    state = make_state(4, contacts=contacts)
    base = torch.tensor([False, False, True, False])
    task = ANYMAL.with_failure_rule(rule)
    terminated, truncated, causes = compute_terminations(task, state, torch.ones(4), base_contact=base)
    assert terminated.tolist() == expected
    assert causes["bad_contact"].tolist() == expected
    assert not truncated.any()


def test_time_out_truncates_and_is_kept_apart():
    # Steps 999 / 1000 / 1000 with a thigh contact (the old rule): only env 1 truncates; env 2 terminates.
    state = make_state(3, contacts=[[0] * 8, [0] * 8, [1] + [0] * 7])
    terminated, truncated, causes = compute_terminations(ANYMAL.with_failure_rule("thigh"), state,
                                                         torch.tensor([999, 1000, 1000]))
    assert terminated.tolist() == [False, False, True]
    assert truncated.tolist() == [False, True, False]
    assert causes["time_out"].tolist() == [False, True, True]


# ---------------------------------------------------------------------------------------------- commands


def test_command_ranges_and_standing_share():
    cfg = CommandConfig(lin_vel_x_range=(0.5, 1.0), lin_vel_y_range=(-0.2, 0.0), ang_vel_z_range=(2.0, 3.0))
    n = 100_000
    command = sample_commands(cfg, n, generator=torch.Generator().manual_seed(0))
    assert command.shape == (n, 3)
    standing = (command == 0).all(dim=1)
    moving = command[~standing]
    for i, (lo, hi) in enumerate([(0.5, 1.0), (-0.2, 0.0), (2.0, 3.0)]):
        assert moving[:, i].min() >= lo and moving[:, i].max() <= hi
    # Standing share 0.02: binomial std sqrt(0.02 * 0.98 / 1e5) = 4.4e-4; allow 5 std.
    assert abs(standing.float().mean().item() - 0.02) < 2.2e-3
    # A standing draw is the exact zero vector; x in [0.5, 1] can never be 0 otherwise.
    assert ((command[:, 0] == 0) == standing).all()


def test_command_sampling_is_deterministic_with_a_generator():
    cfg = CommandConfig()
    a = sample_commands(cfg, 64, generator=torch.Generator().manual_seed(3))
    b = sample_commands(cfg, 64, generator=torch.Generator().manual_seed(3))
    c = sample_commands(cfg, 64, generator=torch.Generator().manual_seed(4))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_resample_interval_bounds():
    steps = sample_resample_steps(CommandConfig(), 10_000, generator=torch.Generator().manual_seed(0))
    # Inclusive [100, 120]: 21 values, each ~476 times in 10k draws, so both ends appear.
    assert steps.min().item() == 100 and steps.max().item() == 120
    assert steps.dtype == torch.int64


def test_update_commands_holds_each_command_for_its_interval():
    cfg = CommandConfig(resample_interval_steps=(3, 3), standing_share=0.0)
    g = torch.Generator().manual_seed(0)
    command = sample_commands(cfg, 2, generator=g)
    steps = torch.tensor([3, 1])
    first = command.clone()
    # Env 1 has 1 step left: resampled on the first call; env 0 (3 left) on the third.
    resampled = []
    for _ in range(3):
        command, steps, mask = update_commands(cfg, command, steps, generator=g)
        resampled.append(mask.tolist())
    assert resampled == [[False, True], [False, False], [True, False]]
    assert not torch.equal(command[0], first[0])
    # Forced envs resample now (e.g. after a reset), whatever their timer.
    _, steps, mask = update_commands(cfg, command, torch.tensor([5, 5]), force=torch.tensor([False, True]),
                                     generator=g)
    assert mask.tolist() == [False, True] and steps.tolist() == [4, 3]


def test_integrate_command_by_hand():
    pose = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]])
    # 1 m/s forward for 2 s: (2, 0); facing +y: (0, 2); 1 m/s forward turning at 1 rad/s for pi s: a half
    # circle of radius 1 to (0, 2) facing backwards (midpoint rule, 50 steps: within 1e-3).
    command = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0]])
    path = integrate_command(pose, command, torch.tensor([2.0, 2.0, math.pi]), 50)
    assert path.shape == (3, 51, 3)
    torch.testing.assert_close(path[:, 0], pose)
    torch.testing.assert_close(path[:, -1], torch.tensor([[2.0, 0.0, 0.0], [0.0, 2.0, math.pi / 2],
                                                          [0.0, 2.0, math.pi]]), atol=1e-3, rtol=0)


def test_safe_commands_stay_in_the_box():
    cmd_cfg, safe_cfg = CommandConfig(), SafeCommandConfig(box_half_extent_m=(2.0, 2.0))
    g = torch.Generator().manual_seed(0)
    n = 2048
    pose = torch.cat([(torch.rand(n, 2, generator=g) * 2 - 1) * 1.9, (torch.rand(n, 1, generator=g) * 2 - 1) * math.pi],
                     dim=1)
    duration = sample_resample_steps(cmd_cfg, n, generator=g).float() * 0.02
    command, fallback = sample_safe_commands(cmd_cfg, safe_cfg, pose, duration, generator=g)
    path = integrate_command(pose, command, duration, safe_cfg.integration_substeps)
    inside = (path[..., :2].abs() <= 2.0).all(dim=-1).all(dim=1)
    assert inside[~fallback].all()
    # Fallbacks walk straight at the origin from inside the box, so they stay inside too.
    assert inside.all()
    assert fallback.float().mean() < 0.05  # most robots find a random command that fits
    # Same generator seed, same commands.
    again, _ = sample_safe_commands(cmd_cfg, safe_cfg, pose, duration, generator=torch.Generator().manual_seed(9))
    again2, _ = sample_safe_commands(cmd_cfg, safe_cfg, pose, duration, generator=torch.Generator().manual_seed(9))
    assert torch.equal(again, again2)


def test_safe_commands_fall_back_toward_origin_when_box_cannot_be_met():
    # Robots 5 m out of a 2 m box: no command keeps them inside, so all fall back.
    pose = torch.tensor([[5.0, 0.0, 0.0], [5.0, 0.0, math.pi / 2], [0.0, -5.0, 0.0]])
    duration = torch.full((3,), 2.0)
    command, fallback = sample_safe_commands(CommandConfig(), SafeCommandConfig(max_retries=3), pose, duration,
                                             generator=torch.Generator().manual_seed(0))
    assert fallback.all()
    # To the origin at 0.5 m/s: world velocity (-0.5, 0). Facing +x: c = (-0.5, 0, 0); facing +y (yaw pi/2):
    # base frame = R(-pi/2) (-0.5, 0) = (0, 0.5). Third robot at (0, -5) facing +x: world (0, 0.5) = base (0, 0.5).
    torch.testing.assert_close(command, torch.tensor([[-0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.5, 0.0]]),
                               atol=1e-6, rtol=0)


def test_fallback_stops_at_the_origin():
    # 0.1 m away with 1 s to go: speed min(0.5, 0.1 / 1) = 0.1 m/s; at the origin: the zero command.
    pose = torch.tensor([[0.1, 0.0, 0.0], [0.0, 0.0, 1.0]])
    command = command_toward_origin(pose, torch.ones(2), 0.5)
    torch.testing.assert_close(command, torch.tensor([[-0.1, 0.0, 0.0], [0.0, 0.0, 0.0]]))


# ---------------------------------------------------------------------------------------------- observations


def test_anymal_observation_layout_is_48():
    assert observation_dim(12) == 48 and observation_dim(29) == 99
    s = observation_slices(12)
    assert [(v.start, v.stop) for v in s.values()] == [(0, 3), (3, 6), (6, 9), (9, 12), (12, 24), (24, 36),
                                                        (36, 48)]
    q = torch.arange(12, dtype=torch.float32)[None]
    state = make_state(1, base_lin_vel_b=[1.0, 2.0, 3.0], base_ang_vel_b=[4.0, 5.0, 6.0],
                       projected_gravity_b=[0.0, 0.0, -1.0], joint_pos=q, joint_vel=-q)
    command, action = torch.tensor([[0.1, 0.2, 0.3]]), torch.full((1, 12), 7.0)
    obs = policy_observation(ANYMAL, state, command, action)
    assert obs.shape == (1, 48)
    torch.testing.assert_close(obs[:, s["base_lin_vel_b"]], torch.tensor([[1.0, 2.0, 3.0]]))
    torch.testing.assert_close(obs[:, s["base_ang_vel_b"]], torch.tensor([[4.0, 5.0, 6.0]]))
    torch.testing.assert_close(obs[:, s["projected_gravity_b"]], torch.tensor([[0.0, 0.0, -1.0]]))
    torch.testing.assert_close(obs[:, s["command"]], command)
    # Joint positions relative to q0 = (0, 0.4, -0.8, ...): q - q0.
    torch.testing.assert_close(obs[:, s["joint_pos"]], q - torch.tensor(ANYMAL.default_joint_pos))
    torch.testing.assert_close(obs[:, s["joint_vel"]], -q)
    torch.testing.assert_close(obs[:, s["last_action"]], action)
    absolute = policy_observation(dataclasses.replace(ANYMAL, obs_joint_pos_relative=False), state, command, action)
    torch.testing.assert_close(absolute[:, s["joint_pos"]], q)


def test_g1_observation_is_99_and_joint_count_is_checked():
    cfg = VelocityTaskConfig.unitree_g1()
    state = make_state(3, num_joints=29, num_contacts=26)
    assert policy_observation(cfg, state, torch.zeros(3, 3), torch.zeros(3, 29)).shape == (3, 99)
    with pytest.raises(TaskError, match="29"):
        policy_observation(ANYMAL, state, torch.zeros(3, 3), torch.zeros(3, 29))
