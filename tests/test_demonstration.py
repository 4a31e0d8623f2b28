"""Stored solutions as demonstrations (agent.demo_episodes): exact replay in the run's env, refusals, storage."""

import csv
import dataclasses

import pytest
from hydra import compose, initialize_config_dir

from bbrl import config
from bbrl.config import CONF_DIR, register
from bbrl.demonstration import PlanPolicy, demonstration_plans
from bbrl.geometry import Block, Pose
from bbrl.rollout import run_episode
from bbrl.search import PlanError
from bbrl.tasks import load_known_solutions
from bbrl.train import train
from bbrl.variants import transform_task

register()
SPANS = ["t04_bridge", "t09_arch", "t13_keystone"]


def compose_cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_a_stored_solution_replays_block_for_block_in_the_run_env_and_solves_as_off_policy_steps():
    env = config.env_from(compose_cfg(f"tasks.names=[{','.join(SPANS)}]"))
    plans, left_out = demonstration_plans(env.tasks, env.physics, None)
    assert left_out == [] and sorted(plans) == [0, 1, 2]
    known = load_known_solutions()
    for i, task in enumerate(env.tasks):
        r = run_episode(env, PlanPolicy(plans), i, keep_transitions=True)
        assert r.solved and r.outcome == "solved" and r.n_blocks == len(known[task.name])
        for placed, stored in zip(r.blocks, known[task.name], strict=True):  # the JSON's poses, to its decimals
            assert placed.shape == stored.shape
            assert abs(placed.pose.x - stored.pose.x) + abs(placed.pose.z - stored.pose.z) < 1e-6
        assert all(int(t["greedy_action"]) == -1 for t in r.transitions)  # none is the learner's greedy choice


def test_a_plan_block_that_is_no_feasible_candidate_is_refused_naming_the_task_and_block():
    env = config.env_from(compose_cfg("tasks.names=[t01_column]"))
    floating = {0: (Block("square", Pose(0.0, 5.5, 0.0)),)}
    with pytest.raises(PlanError, match=r"task 0: block 0 of the plan \(square .*\) is not a feasible candidate"):
        run_episode(env, PlanPolicy(floating), 0)


def test_a_task_that_is_not_the_benchmark_task_of_its_name_gets_no_stored_plan():
    env = config.env_from(compose_cfg("tasks.names=[t04_bridge]"))
    shifted = transform_task(env.tasks[0], "shift+1")  # renamed, and the same task under its old name
    plans, left_out = demonstration_plans([shifted, dataclasses.replace(shifted, name="t04_bridge")], env.physics, None)
    assert plans == {} and left_out == [shifted.name, "t04_bridge"]


def test_demos_in_the_first_episodes_and_guided_searches_on_failed_tasks_are_stored_as_off_policy_episodes(tmp_path):
    over = ["debug=smoke", "agent.hindsight=false", "agent.demo_episodes=1", "agent.guided_width=2",
            "logger.record=none"]  # fmt: skip
    train(compose_cfg(*over), tmp_path)
    with open(tmp_path / "records.csv") as f:
        records = list(csv.DictReader(f))
    with open(tmp_path / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    known = load_known_solutions()
    demos = [(r["episode"], r["task"], r["solved"]) for r in records if r["kind"] == "demo"]
    assert demos == [("1", "t01_column", "True"), ("1", "t13_keystone", "True")]
    assert [int(r["train/demos"]) for r in rows] == [2, 0]
    # the guided search runs from episode 2 on, on the tasks the last greedy pass failed (smoke: ε = 0)
    failed_first = [
        r["task"] for r in records if r["episode"] == "1" and r["kind"] == "greedy" and r["solved"] == "False"
    ]
    guided = [r for r in records if r["kind"] == "guided"]
    assert failed_first and [r["task"] for r in guided] == failed_first and {r["episode"] for r in guided} == {"2"}
    assert [int(r["train/guided"]) for r in rows] == [0, len(guided)]
    # the buffer: each episode's greedy rollouts (no hindsight), episode 1's two solutions, episode 2's guided plans
    blocks = {e: sum(int(r["n_blocks"]) for r in records if r["episode"] == e and r["kind"] == "greedy") for e in "12"}
    assert int(rows[0]["buffer/size"]) == blocks["1"] + len(known["t01_column"]) + len(known["t13_keystone"])
    assert int(rows[1]["buffer/size"]) == int(rows[0]["buffer/size"]) + blocks["2"] + sum(
        int(r["n_blocks"]) for r in guided
    )
    for bad, message in (("agent.demo_episodes=-1", "agent.demo_episodes must be >= 0"),
                         ("agent.guided_width=-1", "agent.guided_width must be >= 0")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            train(compose_cfg("debug=smoke", bad), tmp_path / "bad")
