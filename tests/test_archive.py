"""The archive of best trajectories and the restarted rollouts (agent.restarts): ranking, prefixes, exact replay."""

import pytest
import torch
from tensordict import TensorDict

from bbrl.archive import EpisodeArchive, PrefixPolicy, placement_key, trajectory_of
from bbrl.env import AssemblyEnv
from bbrl.planners import GreedyPolicy, RandomPolicy
from bbrl.rollout import commanded_block, run_episode
from bbrl.tasks import benchmark

TASKS = {t.name: t for t in benchmark()}


def traj(score, *xs, solved=False):
    """A trajectory placing unit squares on the floor at ``xs`` (actions numbered by position)."""
    return trajectory_of(range(len(xs)), [placement_key("square", x, 0.5, 0.0) for x in xs], score, solved)


def test_the_archive_keeps_the_best_distinct_trajectories_by_return():
    archive = EpisodeArchive(n_tasks=2, keep=2, seed=0)
    assert archive.add(0, traj(-3.0, 0, 1))
    assert archive.add(0, traj(-1.0, 0, 2))
    assert not archive.add(0, traj(-1.0, 0, 2))  # the same blocks again
    assert archive.add(0, traj(-2.0, 1, 2))  # better than the worst kept: replaces it
    assert not archive.add(0, traj(-5.0, 3, 4))  # worse than both kept
    assert [t.score for t in archive.best[0]] == [-1.0, -2.0]
    assert archive.best[1] == []  # tasks are kept apart
    assert not archive.add(1, traj(0.0))  # an episode without a step is no restart point


def test_a_prefix_leaves_at_least_one_choice_and_covers_every_cut():
    archive = EpisodeArchive(n_tasks=1, keep=1, seed=3)
    assert archive.prefix(0) is None
    archive.add(0, traj(-1.0, 5))
    assert archive.prefix(0) is None  # one action: nothing to restart from
    full = traj(-0.5, 0, 1, 2, 3)
    archive.add(0, full)
    cuts = set()
    for _ in range(200):
        p = archive.prefix(0)
        assert p.actions == full.actions[: len(p.actions)] and p.placements == full.placements[: len(p.actions)]
        cuts.add(len(p.actions))
    assert cuts == {1, 2, 3}


def test_the_archive_state_round_trips_with_its_draws():
    a = EpisodeArchive(n_tasks=2, keep=3, seed=1)
    for score, xs in [(-2.0, (0, 1, 2)), (-1.0, (3, 4, 5, 6)), (-4.0, (1, 2))]:
        a.add(1, traj(score, *xs, solved=score > -1.5))
    b = EpisodeArchive(n_tasks=2, keep=3, seed=99)
    b.load_state_dict(a.state_dict())
    assert b.best == a.best
    assert [b.prefix(1) for _ in range(10)] == [a.prefix(1) for _ in range(10)]
    with pytest.raises(ValueError, match="holds 2 tasks, this run has 3"):
        EpisodeArchive(n_tasks=3, keep=3, seed=0).load_state_dict(a.state_dict())


def test_bad_archive_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="restart_keep"):
        EpisodeArchive(n_tasks=1, keep=0, seed=0)


def _placements(result):
    return [placement_key(**s.commanded) for s in result.steps]


def test_a_restarted_rollout_rebuilds_the_archived_prefix_then_follows_its_policy():
    env = AssemblyEnv([TASKS["t04_bridge"]], seed=0)
    first = run_episode(env, RandomPolicy(seed=4), 0)
    assert len(first.steps) >= 4
    archived = trajectory_of([s.action for s in first.steps], _placements(first), first.discounted_return, False)
    prefix = trajectory_of(archived.actions[:3], archived.placements[:3], archived.score, False)

    def placed(td, a):
        return placement_key(**commanded_block(td, a).as_dict())

    wrapped = PrefixPolicy(GreedyPolicy(), prefix, placed)
    again = run_episode(env, wrapped, 0)
    assert wrapped.replayed == 3
    assert _placements(again)[:3] == list(archived.placements[:3])  # the same blocks, in the same order
    assert [s.action for s in again.steps][:3] == list(archived.actions[:3])
    # from there the greedy policy decides: step the env by hand through the archived actions, then ask it
    td = env.reset(TensorDict({"task_index": torch.tensor(0)}, []))
    for a in archived.actions[:3]:
        td["action"] = torch.tensor(a)
        td = env.step_mdp(env.step(td))
    choice = int(GreedyPolicy()(td)["action"])
    assert _placements(again)[3] == placed(td, choice)


def test_a_replay_that_does_not_place_the_archived_block_hands_over_at_once():
    env = AssemblyEnv([TASKS["t04_bridge"]], seed=0)
    first = run_episode(env, RandomPolicy(seed=4), 0)
    placements = _placements(first)[:3]
    wrong = (placements[0], placement_key("square", 99.0, 0.5, 0.0), placements[2])  # no such block at step 2
    prefix = trajectory_of([s.action for s in first.steps][:3], wrong, first.discounted_return, False)
    wrapped = PrefixPolicy(GreedyPolicy(), prefix, lambda td, a: placement_key(**commanded_block(td, a).as_dict()))
    again = run_episode(env, wrapped, 0)
    assert wrapped.replayed == 1
    assert _placements(again)[0] == placements[0]
    never = PrefixPolicy(GreedyPolicy(), prefix, lambda *_: None)  # no placement ever matches
    assert _placements(run_episode(env, never, 0)) == _placements(run_episode(env, GreedyPolicy(), 0))
    assert never.replayed == 0
