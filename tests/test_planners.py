"""Planner policies on the env: random, greedy (hand-checked) and closed-loop beam search."""

import numpy as np
import shapely
import torch
from tensordict import TensorDict

from bbrl.assembly import Physics
from bbrl.backend import SimBackend
from bbrl.config import physics_preset
from bbrl.env import AssemblyEnv
from bbrl.geometry import Block, Pose
from bbrl.planners import BeamPolicy, GreedyPolicy, RandomPolicy
from bbrl.rollout import run_episode
from bbrl.stability import ContactModel
from bbrl.tasks import Obstacle, Task, benchmark, load_known_solutions

TASKS = {t.name: t for t in benchmark()}
SOLUTIONS = load_known_solutions()


def tiny_td(rewards_per_candidate, mask):
    k = len(mask)
    cands = torch.zeros((k, 4, 4), dtype=torch.bool)
    field = torch.zeros((4, 4))
    for i, r in enumerate(rewards_per_candidate):
        cands[i, 0, i % 4] = True
        field[0, i % 4] = r
    return TensorDict({"candidates": cands, "reward_field": field, "action_mask": torch.tensor(mask)}, batch_size=[])


def test_greedy_picks_the_best_immediate_reward_among_feasible_candidates():
    td = tiny_td([0.1, 0.7, 0.3, 0.9], [True, True, True, False])  # the best one is masked
    assert int(GreedyPolicy()(td)["action"]) == 1


def test_random_policy_only_picks_feasible_candidates():
    pol = RandomPolicy(seed=0)
    mask = [False, True, False, True]
    picks = {int(pol(tiny_td([0, 0, 0, 0], mask))["action"]) for _ in range(50)}
    assert picks == {1, 3}


def test_policies_handle_batched_tensordicts():
    td = torch.stack([tiny_td([0.1, 0.7, 0.3, 0.2], [True] * 4), tiny_td([0.9, 0.1, 0.3, 0.2], [True] * 4)])
    assert GreedyPolicy()(td)["action"].tolist() == [1, 0]


def test_beam_policy_solves_t13_with_as_few_blocks_as_the_known_solution():
    task = TASKS["t13_keystone"]
    env = AssemblyEnv([task])
    # exact placement: no noise to be robust to (the closed-loop noise check may take one block more, and costs)
    r = run_episode(env, BeamPolicy([task], width=32, noise=None), 0)
    assert r.solved and r.n_blocks == len(SOLUTIONS[task.name])


def test_beam_policy_replans_from_the_observed_state_under_placement_noise():
    task = TASKS["t01_column"]
    physics = Physics(contact=ContactModel(tol=0.04, angle_tol_deg=3.0))
    env = AssemblyEnv([task], backend=SimBackend(noise_xz=0.01, noise_theta_deg=0.5, seed=1), physics=physics)
    pol = BeamPolicy([task], physics, width=16)
    r = run_episode(env, pol, 0)
    # Solved in the executed world: some block as it landed covers the target (checked with shapely).
    landed = [Block(p["shape"], Pose(p["x"], p["z"], p["theta"])) for p in r.placements]
    target = shapely.Point(task.targets[0])
    assert r.solved and r.outcome == "solved" and any(shapely.Polygon(b.polygon).covers(target) for b in landed)
    assert pol.replans >= 2  # the noisy first block left the plan, so it planned again from what it saw
    executed = np.array([[p["x"], p["z"]] for p in r.placements])
    commanded = np.array([[s.commanded["x"], s.commanded["z"]] for s in r.steps])
    assert not np.allclose(executed, commanded)


#: The squares-only counterweight task t06 was before its redesign: no robust plan exists (squares on
#: half-block offsets overhang their support by 0 or by 0.5, the centroid then exactly over the edge).
NO_PLAN = Task("squares_counterweight", ((2.5, 2.5),),
               tuple(Obstacle(x, 0.45, 0.9) for x in (2.0, 2.9, 3.8)), ("square",))  # fmt: skip


def test_beam_policy_says_when_it_finds_no_plan_and_records_where(caplog):
    # the policy must say so at every replan, not fall back to the greedy choice silently
    task = NO_PLAN
    env = AssemblyEnv([task], physics=physics_preset("robust"))
    pol = BeamPolicy([task], physics_preset("robust"), width=4)
    with caplog.at_level("WARNING", logger="bbrl.planners"):
        r = run_episode(env, pol, 0, max_steps=2)
    assert not r.solved and pol.no_plan == 2
    assert pol.no_plan_states == [("squares_counterweight", 0), ("squares_counterweight", 1)]
    assert sum("no plan reaches the targets of squares_counterweight" in m for m in caplog.messages) == 2


def test_from_the_empty_assembly_a_stored_robust_plan_replaces_a_searched_one_that_is_not(monkeypatch):
    from bbrl.assembly import Assembly
    from bbrl.search import SearchResult

    task = TASKS["t11_hook"]
    chain = (  # the beam's t11 plan: stands exactly, about half of the closed-loop noisy draws stand
        Block("square", Pose(-2.5, 0.5, 0.0)),
        Block("square", Pose(0.5, 0.5, 0.0)),
        Block("trapezoid", Pose(0.5, 1.4811252243246882, 180.0)),
        Block("trapezoid", Pose(1.0, 2.347150628109127, 180.0)),
        Block("square", Pose(1.5, 3.2320508075688776, 0.0)),
    )
    searched = SearchResult(task.name, True, chain, 0.032, 0, 0.0, 64, True, 5)
    robust = physics_preset("robust")  # with the robot env's tolerances for observed states (conf/env/robot.yaml)
    physics = Physics(robust.actions, robust.contact.replace(tol=0.03, angle_tol_deg=3.0))
    pol = BeamPolicy([task], physics, width=8)
    # the search for a robust plan one block longer finds none (as the width-64 beam on t11)
    monkeypatch.setattr("bbrl.planners.best_plan", lambda *a, **k: SearchResult(task.name, False, (), 0.0, 0, 0.0, 8))
    r = pol._robust(0, Assembly(task), searched)
    assert r.blocks == tuple(SOLUTIONS[task.name]) and pol.stored_plans == 1 and r.stands
    # a task of the same name built differently gets no stored plan; nor does any task with known_plans={}
    moved = Task(task.name, task.targets, (Obstacle(2.0, 1.2, 1.0),))
    assert pol._stored_plan(Assembly(moved)) is None
    assert BeamPolicy([task], known_plans={})._stored_plan(Assembly(task)) is None
    # t07's stored towers reach their targets with a corner (x = 3.0, z = 4.0): not 0.1 deep, so not a stored plan
    towers = TASKS["t07_twin_towers"]
    corner = (
        max(b.polygon[:, 0].max() for b in SOLUTIONS[towers.name]),
        max(b.polygon[:, 1].max() for b in SOLUTIONS[towers.name]),
    )
    assert tuple(np.round(corner, 9)) == tuple(towers.targets[1])
    assert BeamPolicy([towers], physics)._stored_plan(Assembly(towers)) is None
