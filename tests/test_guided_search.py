"""The beam search guided by the learned Q (agent.guided_width): greedy at width 1, scores are returns, plans replay."""

import pytest
from hydra import compose, initialize_config_dir

from bbrl import config
from bbrl.config import CONF_DIR, register
from bbrl.demonstration import PlanPolicy
from bbrl.guided_search import guided_beam
from bbrl.nets import SuccessorFeatures
from bbrl.planners import GreedyPolicy
from bbrl.rollout import run_episode

register()


def make_env(names):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return config.env_from(compose("config", overrides=[f"tasks.names=[{','.join(names)}]"]))


def same_blocks(a, b):
    """The same placements in the same order (the env reports poses to 1e-6)."""
    return len(a) == len(b) and all(
        x.shape == y.shape
        and abs(x.pose.x - y.pose.x) + abs(x.pose.z - y.pose.z) + abs(x.pose.theta - y.pose.theta) < 1e-5
        for x, y in zip(a, b, strict=True)
    )


def fresh_net():
    # residual with a zeroed head: Q = <phi(S, A), w> exactly, the immediate reward (reach bonus included)
    return SuccessorFeatures([4, 8], bf16=False)


def test_width_one_with_the_untrained_residual_net_is_the_immediate_reward_greedy_rollout():
    env = make_env(["t02_tower"])
    greedy = run_episode(env, GreedyPolicy(), 0, gamma=0.9)
    plan = guided_beam(fresh_net(), env.tasks[0], env.physics, env.feature_spec, width=1, gamma=0.9)
    assert plan.solved == greedy.solved and same_blocks(plan.blocks, greedy.blocks)
    # the score of a finished plan is its discounted return: the last step's future is exactly 0
    assert plan.score == pytest.approx(greedy.discounted_return, abs=1e-4)


def test_a_plan_replays_in_the_env_as_feasible_steps_and_its_solved_flag_is_the_envs():
    env = make_env(["t13_keystone", "t05_ledge"])
    for i, task in enumerate(env.tasks):
        plan = guided_beam(fresh_net(), task, env.physics, env.feature_spec, width=3, gamma=0.9)
        r = run_episode(env, PlanPolicy({i: plan.blocks}), i, gamma=0.9)
        assert same_blocks(r.blocks, plan.blocks) and r.solved == plan.solved
        assert plan.score == pytest.approx(r.discounted_return, abs=1e-4)
        assert plan.evaluated > 0


def test_a_beam_width_below_one_is_refused():
    env = make_env(["t01_column"])
    with pytest.raises(ValueError, match="beam width >= 1"):
        guided_beam(fresh_net(), env.tasks[0], env.physics, env.feature_spec, width=0, gamma=0.9)


def test_the_command_runs_a_shipped_policy_and_names_an_unknown_task(capsys):
    from bbrl.config import REPO_ROOT
    from bbrl.guided_search import main

    policy = str(REPO_ROOT / "outputs/reference/paper_protocol/seed0/policy.pt")
    assert main([policy, "--width", "1", "--tasks", "t01_column"]) == 0
    assert "solved 1 of 1 at width 1" in capsys.readouterr().out  # the shipped seed 0 solves t01 greedily
    assert main([policy, "--tasks", "t99_nothing"]) == 2
    assert "no task 't99_nothing'" in capsys.readouterr().err
