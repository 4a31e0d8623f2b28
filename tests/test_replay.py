"""TransitionReplay's draws: uniform with unit weights, or prioritised by the error in Q units (hand-computed)."""

from collections import defaultdict

import pytest
import torch

from bbrl.features import FeatureSpec
from bbrl.loss import SuccessorFeatureLoss
from bbrl.replay import TransitionReplay
from bbrl.tasks import Task
from tests.test_hindsight import BLOCKS, _play
from tests.test_loss import ScaledAction, batch

TASK = Task("far", ((4.5, 9.4),), max_blocks=3)


def _replay(alpha=0.0, beta=0.0, eps=0.01, capacity=32):
    return TransitionReplay(capacity, 4, FeatureSpec(), seed=0, n_step=1, priority_alpha=alpha, priority_beta=beta,
                            priority_eps=eps, task_images=torch.zeros(1, 2, 64, 64),
                            reward_fields=torch.zeros(1, 2, 64, 64))  # fmt: skip


def test_uniform_draws_carry_unit_weights():
    replay = _replay()
    replay.add_episode(_play(TASK, BLOCKS), version=0)
    sample = replay.sample(50)
    assert not replay.prioritized
    assert torch.equal(sample["weight"], torch.ones(50))
    assert set(sample["index"].tolist()) <= {0, 1, 2}


def test_prioritised_draws_follow_p_alpha_and_weigh_by_p_min_over_p_beta():
    replay = _replay(alpha=0.5, beta=1.0, eps=1.0)
    replay.add_episode(_play(TASK, BLOCKS), version=0)
    replay.update_priority(torch.tensor([0, 1, 2]), torch.tensor([0.0, 3.0, 8.0]))  # p = 1, 4, 9 (+ eps = 1)
    # P = sqrt(p) / sum = 1/6, 2/6, 3/6; weights (P_min / P)^1 = 1, 1/2, 1/3
    assert replay.probabilities().tolist() == pytest.approx([1 / 6, 2 / 6, 3 / 6])
    sample = replay.sample(3000)
    freq = torch.bincount(sample["index"], minlength=3).double() / 3000
    assert freq.tolist() == pytest.approx([1 / 6, 2 / 6, 3 / 6], abs=0.03)  # > 3 standard deviations
    by_slot = {int(i): float(w) for i, w in zip(sample["index"], sample["weight"], strict=True)}
    assert by_slot == pytest.approx({0: 1.0, 1: 0.5, 2: 1 / 3})


def test_a_new_transition_gets_the_largest_priority_seen():
    replay = _replay(alpha=1.0)
    replay.add_episode(_play(TASK, BLOCKS), version=0)
    assert replay.priority[:3].tolist() == [1.0, 1.0, 1.0]  # nothing measured yet: all equal
    replay.update_priority(torch.tensor([0, 1, 2]), torch.tensor([0.09, 4.99, 0.49]))
    idx = replay.add_episode(_play(TASK, BLOCKS[:1]), version=0)
    assert replay.priority[idx].tolist() == pytest.approx([5.0])  # 4.99 + eps
    assert replay.priority[:3].tolist() == pytest.approx([0.1, 5.0, 0.5])


def test_priorities_survive_a_checkpoint():
    replay = _replay(alpha=1.0)
    replay.add_episode(_play(TASK, BLOCKS), version=0)
    replay.update_priority(torch.tensor([1]), torch.tensor([2.99]))
    again = _replay(alpha=1.0)
    again.load_state_dict(replay.state_dict())
    assert again.priority[:3].tolist() == pytest.approx([1.0, 3.0, 1.0]) and again.max_priority == pytest.approx(3.0)


def test_invalid_priority_settings_are_rejected_by_name():
    with pytest.raises(ValueError, match="priority_alpha"):
        _replay(alpha=-1.0)
    with pytest.raises(ValueError, match="priority_beta"):
        _replay(alpha=0.6, beta=1.5)


def test_the_loss_weighs_each_sample_and_reports_its_error_in_q_units():
    loss = SuccessorFeatureLoss(ScaledAction(0.5), gamma=0.9)
    td = batch([False, True])
    field = torch.zeros(2, 2, 4, 4)
    field[:, 0] = 2.0  # w = 2 on every occupancy pixel
    td["reward_field"] = field
    # sample 0: psi 0.5 at (0,0); Y = 1 at (0,0) + 0.45 at (1,0): error image -0.5, -0.45 -> Q error 2 * 0.95
    # sample 1 (terminal): psi 0.5 at (0,1), Y = 1 there -> Q error 2 * 0.5
    out = loss(td)
    assert out["q_error"].tolist() == pytest.approx([1.9, 1.0])
    per_sample = [(0.5**2 + 0.45**2) / 32, 0.5**2 / 32]
    assert float(out["loss_sf"]) == pytest.approx(sum(per_sample) / 2)
    td["weight"] = torch.tensor([0.0, 1.0])
    assert float(loss(td)["loss_sf"]) == pytest.approx(per_sample[1] / 2)
    td["weight"] = torch.tensor([1.0, 0.25])
    assert float(loss(td)["loss_sf"]) == pytest.approx((per_sample[0] + 0.25 * per_sample[1]) / 2)


class _Noop:
    def step(self):
        pass


def _learner(replay, loss):
    """The parts of a Learner that update() touches; lr = 0, so the network stays as it was."""

    class L:
        pass

    learner = L()
    learner.replay, learner.loss = replay, loss
    learner.optimizer = torch.optim.SGD(loss.parameters(), lr=0.0)
    learner.diagnostics = defaultdict(list)
    learner.grad_steps, learner.target_version = 0, 0
    learner.target_updater = _Noop()
    return learner


def _agent(**kw):
    from omegaconf import OmegaConf

    base = {"batch_size": 4, "candidate_chunk": 8, "n_policy_iter": 1, "n_optim_iter": 3, "working_set": 0,
            "grad_clip": 0.0, "target_eval": "online"}  # fmt: skip
    return OmegaConf.create({**base, **kw})


def test_update_feeds_each_batch_error_back_as_its_priority():
    from bbrl.train import Timers, update

    replay = _replay(alpha=0.01)  # nearly uniform: every slot is drawn in 12 draws
    replay.add_episode(_play(TASK, BLOCKS), version=0)
    loss = SuccessorFeatureLoss(ScaledAction(0.5), gamma=0.9)
    learner = _learner(replay, loss)
    a = _agent()
    fields = torch.zeros(1, 2, 64, 64)
    fields[0, 0] = -1.0  # every occupied pixel costs 1
    update(learner, a, (replay.task_images, fields), torch.device("cpu"), Timers())
    # lr = 0: the network is the one that measured the errors; each slot's priority is its |Q error| + eps
    for slot in range(3):
        row = replay.buffer[torch.tensor([slot])]
        error = float(loss(replay.loss_batch(row, replay.task_images, fields))["q_error"][0])
        assert error > 0.1  # psi = 0.5 phi is not the target: the errors are not trivially zero
        assert float(replay.priority[slot]) == pytest.approx(error + replay.priority_eps, rel=1e-5)
    assert replay.max_priority == pytest.approx(float(replay.priority[:3].max()))


def test_an_empty_prioritised_buffer_says_so():
    with pytest.raises(RuntimeError, match="empty"):
        _replay(alpha=0.6).sample(4)


def test_the_sample_is_a_tensordict_of_stored_rows():
    replay = _replay(alpha=0.6)
    replay.add_episode(_play(TASK, BLOCKS), version=0)
    sample = replay.sample(8)
    assert sample.batch_size == torch.Size([8])
    stored = replay.buffer[sample["index"]]
    assert torch.equal(sample["state"], stored["state"]) and torch.equal(sample["action_image"],
                                                                          stored["action_image"])  # fmt: skip


def test_with_target_evaluation_the_working_sets_next_successors_are_computed_once_and_give_the_same_losses():
    from bbrl.train import Timers, update

    replay = _replay()
    replay.add_episode(_play(TASK, BLOCKS), version=0)
    loss = SuccessorFeatureLoss(ScaledAction(0.5), gamma=0.9, target_eval="target")
    from torchrl.objectives import HardUpdate

    HardUpdate(loss, value_network_update_interval=1)
    with torch.no_grad():
        loss.target_value_network_params["module", "scale"].fill_(2.0)  # target differs from online
    learner = _learner(replay, loss)
    fields = torch.zeros(1, 2, 64, 64)
    fields[0, 0] = -1.0
    start = replay.generator.get_state()
    losses, _ = update(learner, _agent(working_set=6, n_optim_iter=4, target_eval="target"),
                       (replay.task_images, fields), torch.device("cpu"), Timers())  # fmt: skip
    # the same draws, each batch's loss computed with Ψ(S', A') evaluated inside the loss
    replay.generator.set_state(start)
    pool = replay.sample(6)
    expected = []
    for _ in range(4):
        batch = pool[torch.randint(6, (4,), generator=replay.generator)]
        expected.append(float(loss(replay.loss_batch(batch, replay.task_images, fields))["loss_sf"]))
    assert losses == pytest.approx(expected, rel=1e-6)
    assert len(set(round(x, 9) for x in losses)) > 1  # the batches differ


def test_a_precomputed_next_successor_is_refused_with_online_evaluation():
    loss = SuccessorFeatureLoss(ScaledAction(0.5), gamma=0.9)
    td = batch([False])
    td["next_successor"] = torch.zeros(1, 2, 4, 4)
    with pytest.raises(ValueError, match="target_eval='target'"):
        loss(td)


def test_with_reach_at_target_the_stored_targets_reach_mass_lies_at_the_target():
    # Two squares build a column at x = -2; the second reaches the target (-2, 2), the midpoint of
    # its top face. Its pixels nearest the target, by hand (pixel (i, j) at x = -5 + (j + 1/2) p,
    # z = 10 - (i + 1/2) p, p = 10/64): (51, 19) d² 0.0044, (51, 18) 0.0141, (52, 19) and (51, 20)
    # 0.0434 (next (52, 18), 0.0532). The first transition's 5-step target (the episode ends at its
    # second step) holds γ · a / 4 on each of them in the reach channel, and nothing elsewhere.
    from bbrl import features
    from bbrl.env import AssemblyEnv

    task = Task("column", ((-2.0, 2.0),), max_blocks=3)
    spec = FeatureSpec(reach_at="target")
    env = AssemblyEnv([task], feature_spec=spec)
    replay = TransitionReplay(8, 2, spec, seed=0, n_step=5, gamma=0.9, task_images=env.task_images,
                              reward_fields=env.reward_fields)  # fmt: skip
    steps = _play(task, BLOCKS[:2])
    assert int(steps[-1]["next", "targets_reached"]) == 1
    replay.add_episode(steps, version=0, max_blocks=task.max_blocks)
    stored = replay.buffer[:2]
    expected = torch.zeros(64, 64)
    for i, j in ((51, 19), (51, 18), (52, 19), (51, 20)):
        expected[i, j] = 0.9 * spec.pixels_per_unit_area / features.REACH_PIXELS
    assert torch.allclose(stored["target_image"][0, 1].float(), expected, atol=1e-2)
    assert torch.allclose(stored["target_image"][1, 1].float(), expected / 0.9, atol=1e-2)
