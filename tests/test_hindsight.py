"""Hindsight relabelling: the retold episode is exactly what the env reports on the relabelled task."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from bbrl.env import SOLVED, AssemblyEnv
from bbrl.features import FeatureSpec
from bbrl.geometry import Block, Pose
from bbrl.hindsight import hindsight_targets, relabel, top_point
from bbrl.replay import TransitionReplay
from bbrl.tasks import Task


def _index(td, block):
    params = td["candidate_params"][: int(td["action_mask"].sum())].numpy()
    same = (params[:, 0] == 0) & np.isclose(params[:, 1], block.pose.x) & np.isclose(params[:, 2], block.pose.z)
    hit = np.nonzero(same)[0]
    assert len(hit) == 1, block
    return int(hit[0])


def _play(task, blocks, policy_greedy=None):
    """Env transitions (as run_episode keeps them) of placing ``blocks`` (squares) in order on ``task``."""
    env = AssemblyEnv([task])
    td = env.reset(TensorDict({"task_index": torch.tensor([0])}, batch_size=[]))
    out = []
    for b in blocks:
        td["action"] = torch.tensor(_index(td, b))
        td["greedy_action"] = td["action"].clone()
        td = env.step(td)
        out.append(td.clone())
        done = bool(td["next", "done"])
        td = env.step_mdp(td)
        if done:
            break
    return out


FAR = Task("far", ((4.5, 9.4),), max_blocks=3)  # a target no three blocks reach
BLOCKS = [Block("square", Pose(-2.0, 0.5, 0.0)), Block("square", Pose(-2.0, 1.5, 0.0)),
          Block("square", Pose(2.0, 0.5, 0.0))]  # fmt: skip


def test_the_top_point_is_the_midpoint_of_the_upper_face():
    assert np.allclose(top_point(BLOCKS[1].polygon), [-2.0, 2.0])
    trapezoid = Block("trapezoid", Pose(1.0, 0.0, 0.0)).polygon
    top = top_point(trapezoid)
    assert top[1] == pytest.approx(trapezoid[:, 1].max()) and top[0] == pytest.approx(1.0)
    polys = np.stack([b.polygon for b in BLOCKS])
    assert np.allclose(hindsight_targets(polys, 1), [[-2.0, 2.0]])  # the highest block's top
    assert np.allclose(hindsight_targets(polys, 2), [[-2.0, 2.0], [-2.0, 1.0]])  # then the next highest (earliest)
    assert hindsight_targets(polys[:1], 2) is None


def test_a_failed_episode_relabelled_is_the_episode_the_env_reports_on_the_relabelled_task():
    steps = _play(FAR, BLOCKS)
    assert len(steps) == 3 and not bool(steps[-1]["next", "outcome"] == SOLVED)
    new, told = relabel(FAR, steps, FeatureSpec(), task_index=7)
    assert new.targets == ((-2.0, 2.0),) and new.obstacles == FAR.obstacles
    # cut at the first full reach: block 2 reaches (-2, 2); block 3 is dropped
    assert len(told) == 2
    truth = _play(new, BLOCKS)
    assert len(truth) == 2 and int(truth[-1]["next", "outcome"]) == SOLVED
    for a, b in zip(told, truth, strict=True):
        for key in ["candidate_reach", "candidate_ends", "candidates", "state"]:
            assert torch.equal(a[key], b[key]), key
        for key in ["candidate_reach", "candidate_ends", "done", "terminated", "outcome", "targets_reached"]:
            assert torch.equal(a["next", key], b["next", key]), key
        assert float(a["next", "reward"]) == pytest.approx(float(b["next", "reward"]), rel=1e-6)
        assert int(a["task_index"]) == 7 and int(a["next", "task_index"]) == 7


def test_a_solved_episode_is_not_relabelled():
    near = Task("near", ((-2.0, 1.0),), max_blocks=3)
    assert relabel(near, _play(near, BLOCKS), FeatureSpec(), 1) is None


def test_relabelled_episodes_bootstrap_one_step_and_name_their_own_task_images():
    steps = _play(FAR, BLOCKS)
    spec = FeatureSpec()
    replay = TransitionReplay(32, 2, spec, n_step=5, gamma=0.9, task_images=torch.zeros(1, 2, 64, 64),
                              reward_fields=torch.zeros(1, 2, 64, 64))  # fmt: skip
    replay.add_episode(steps, version=0)
    slot = replay.add_task(torch.ones(2, 64, 64), torch.full((2, 64, 64), 2.0))
    assert slot == 1 and replay.task_images.shape[0] == 2 and float(replay.reward_fields[1].max()) == 2.0
    _, told = relabel(FAR, steps, spec, slot)
    idx = replay.add_episode(told, version=0, on_policy=False)
    stored = replay.buffer[idx]
    assert stored["discount"].tolist() == pytest.approx([0.9, 0.9])  # one-step windows: actions not greedy for T'
    assert stored["task_index"].tolist() == [1, 1]
    assert stored["terminal"].tolist() == [False, True]
    assert (replay.cache_version[idx] == torch.tensor([-1, 0])).all()  # A' recomputed when sampled; terminal: none
    original = replay.buffer[torch.arange(3)]
    assert original["discount"].tolist() == pytest.approx([0.9**3, 0.9**2, 0.9])  # on-policy: n-step to the end
