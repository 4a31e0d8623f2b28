"""SuccessorFeatureLoss: targets by hand, terminal transitions, target network, masked next candidates."""

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.objectives import HardUpdate

from bbrl.features import FeatureSpec, action_features
from bbrl.loss import SuccessorFeatureLoss
from bbrl.replay import TransitionReplay


class ScaledAction(nn.Module):
    """Ψ(S, A, T) = scale · φ(A): a network whose output is known by hand."""

    def __init__(self, scale=1.0):
        super().__init__()
        self.scale = nn.Parameter(torch.tensor(float(scale)))

    def forward(self, state, action, task, ends=None, reach=None):
        return self.scale * self.phi(action, reach, task)

    def phi(self, action, reach, task):  # the features' phi(S, A) (reach_at=block), as SuccessorFeatures.phi
        return action_features(action, torch.zeros(len(action)) if reach is None else reach)


def images(*pixels, d=4):
    out = torch.zeros((len(pixels), d, d), dtype=torch.bool)
    for k, (i, j) in enumerate(pixels):
        out[k, i, j] = True
    return out


def batch(terminal):
    n = len(terminal)
    return TensorDict(
        {
            "state": torch.zeros(n, 4, 4),
            "action_image": images(*[(0, k) for k in range(n)]),
            "task": torch.zeros(n, 2, 4, 4),
            "next_state": torch.zeros(n, 4, 4),
            "next_action_image": images(*[(1, k) for k in range(n)]),
            "terminal": torch.tensor(terminal),
        },
        batch_size=[n],
    )


def test_target_is_action_image_plus_discounted_successor_of_the_next_action():
    gamma, scale = 0.9, 0.5
    loss = SuccessorFeatureLoss(ScaledAction(scale), gamma=gamma)
    out = loss(batch([False]))
    # psi = 0.5 at pixel (0,0); Y = 1 at (0,0) + 0.9 * 0.5 at (1,0): error image has (0.5)^2 + (0.45)^2 over
    # 2 channels x 16 px (the reach channel is 0: no target reached)
    expected = ((1 - scale) ** 2 + (gamma * scale) ** 2) / 32
    assert float(out["loss_sf"]) == pytest.approx(expected)


def test_terminal_transitions_regress_onto_the_action_image_alone():
    loss = SuccessorFeatureLoss(ScaledAction(1.0), gamma=0.9)
    assert float(loss(batch([True, True]))["loss_sf"]) == pytest.approx(0.0)
    mixed = float(loss(batch([True, False]))["loss_sf"])
    assert mixed == pytest.approx((0.9**2) / 32 / 2)  # only the live transition contributes


def test_target_eval_chooses_which_network_evaluates_the_next_successor():
    online = SuccessorFeatureLoss(ScaledAction(1.0), gamma=1.0, target_eval="online")
    target = SuccessorFeatureLoss(ScaledAction(1.0), gamma=1.0, target_eval="target")
    for lm in (online, target):
        HardUpdate(lm, value_network_update_interval=1)
        with torch.no_grad():
            lm.target_value_network_params["module", "scale"].fill_(3.0)
    # online: psi(S',A') = 1 -> error 1 px of 1; target: psi(S',A') = 3 -> error 1 px of 9
    assert float(online(batch([False]))["loss_sf"]) == pytest.approx(1 / 32)
    assert float(target(batch([False]))["loss_sf"]) == pytest.approx(9 / 32)


def test_next_actions_take_the_argmax_of_the_target_networks_q():
    loss = SuccessorFeatureLoss(ScaledAction(1.0))
    field = torch.zeros(1, 2, 4, 4)
    field[0, 0, 2, 3] = 5.0
    cands = images((0, 0), (2, 3), (1, 1))
    assert loss.next_actions(torch.zeros(1, 4, 4), torch.zeros(1, 2, 4, 4), field, [cands]) == [1]
    # a negative target network makes the rewarded candidate the worst
    with torch.no_grad():
        loss.target_value_network_params["module", "scale"].fill_(-1.0)
    assert loss.next_actions(torch.zeros(1, 4, 4), torch.zeros(1, 2, 4, 4), field, [cands]) == [0]  # first of the ties


def test_refresh_never_offers_masked_candidates_to_the_argmax():
    spec = FeatureSpec()
    replay = TransitionReplay(capacity=4, batch_size=1, spec=spec)
    params = torch.zeros(160, 4)
    params[:2] = torch.tensor([[0, -3.0, 0.5, 0.0], [0, 3.0, 0.5, 0.0]])
    params[2:] = torch.tensor([0, 0.0, 0.5, 0.0])  # padding that would be the best choice if evaluated
    data = TensorDict(
        {
            "state": torch.zeros(1, 64, 64, dtype=torch.uint8),
            "action_image": torch.zeros(1, 64, 64, dtype=torch.bool),
            "next_state": torch.zeros(1, 64, 64, dtype=torch.uint8),
            "next_params": params[None],
            "next_ends": torch.zeros(1, 160, dtype=torch.bool),
            "next_reach": torch.zeros(1, 160, dtype=torch.int8),
            "action_ends": torch.tensor([False]),
            "action_reach": torch.zeros(1, dtype=torch.int8),
            "next_n": torch.tensor([2]),
            "task_index": torch.tensor([0]),
            "terminal": torch.tensor([False]),
            "reward": torch.zeros(1),
        },
        batch_size=[1],
    )
    replay.buffer.extend(data)
    seen = []

    class Spy:
        def next_actions(self, states, tasks, fields, candidates, chunk, ends=None, reach=None):
            seen.extend(candidates)
            return [0 for _ in candidates]

    sample = replay.sample()
    assert replay.refresh(sample, Spy(), version=1, task_images=torch.zeros(1, 2, 64, 64),
                          reward_fields=torch.zeros(1, 2, 64, 64)) == 1  # fmt: skip
    assert len(seen) == 1 and seen[0].shape[0] == 2
    assert replay.cache_version[0] == 1
    assert replay.refresh(replay.sample(), Spy(), 1, torch.zeros(1, 2, 64, 64), torch.zeros(1, 2, 64, 64)) == 0


def test_invalid_loss_parameters_are_rejected():
    with pytest.raises(ValueError, match="target_eval"):
        SuccessorFeatureLoss(ScaledAction(), target_eval="double")
    with pytest.raises(ValueError, match="gamma"):
        SuccessorFeatureLoss(ScaledAction(), gamma=1.5)


def test_actions_that_end_the_episode_have_no_future_in_the_network():
    from bbrl.nets import SuccessorFeatures

    net = SuccessorFeatures((4, 8), residual=True)
    torch.nn.init.constant_(net.unet.head.bias, 0.7)  # a network that predicts future mass everywhere
    state, task = torch.zeros(2, 64, 64), torch.zeros(2, 2, 64, 64)
    action = torch.zeros(2, 64, 64, dtype=torch.bool)
    action[:, 10, 10] = True
    psi = net(state, action, task, ends=torch.tensor([True, False]))
    assert torch.equal(psi[0, 0], action[0].float()) and not psi[0, 1].any()  # exactly phi(S, A)
    assert psi[1].sum() > action[1].sum()


def fake_episode(n, d=4, k=3, explored=()):
    """An episode of n steps on 4x4 images: action t lights pixel (0, t); the last step ends it.

    The policy's greedy choice is candidate 0 (the action taken), except at the steps in ``explored``
    (greedy 1: the action taken was exploratory)."""
    steps = []
    for t in range(n):
        cands = torch.zeros((k, d, d), dtype=torch.bool)
        cands[0, 0, t] = True
        nxt = TensorDict(
            {
                "state": torch.full((d, d), float(t + 1)),
                "candidate_params": torch.full((k, 4), float(t + 1), dtype=torch.float64),
                "candidate_ends": torch.zeros(k, dtype=torch.bool),
                "action_mask": torch.tensor([True, True, False]),
                "done": torch.tensor([t == n - 1]),
                "reward": torch.tensor([-1.0]),
            },
            batch_size=[],
        )
        steps.append(
            TensorDict(
                {
                    "state": torch.full((d, d), float(t)),
                    "candidates": cands,
                    "candidate_ends": torch.zeros(k, dtype=torch.bool),
                    "action": torch.tensor(0),
                    "greedy_action": torch.tensor(1 if t in explored else 0),
                    "task_index": torch.tensor([0]),
                    "next": nxt,
                },
                batch_size=[],
            )
        )
    return steps


def test_n_step_targets_sum_the_discounted_actions_and_bootstrap_n_steps_later():
    from bbrl.replay import compact

    g = 0.5
    data, greedy_next, _, _ = compact(fake_episode(3), n_step=2, gamma=g)
    t0 = data["target_image"][0, 0].float()
    assert t0[0, 0] == 1.0 and t0[0, 1] == g and t0.sum() == 1 + g  # φ(A0) + γ φ(A1)
    assert not data["target_image"][:, 1].any()  # no target reached: the reach channel is empty
    assert data["discount"].tolist() == [g**2, g**2, g]  # the last step has only one step left
    assert data["next_state"][0, 0, 0] == 2 and data["next_state"][1, 0, 0] == 3  # S_{t+2}, S_3 at the end
    assert data["terminal"].tolist() == [False, True, True]
    assert greedy_next[0, 0, 2]  # the greedy choice at S_2 (candidate 0 lights pixel (0, 2)) is A' of step 0
    one, _, _, _ = compact(fake_episode(3), n_step=1, gamma=g)
    assert torch.equal(one["target_image"][:, 0].float(), one["action_image"].float())
    assert one["discount"].tolist() == [g, g, g]


def _dead_end(steps, n_blocks):
    for t, step in enumerate(steps):
        step["next", "outcome"] = torch.tensor([2 if t == len(steps) - 1 else 0])  # DEAD_END at the end
        step["next", "n_blocks"] = torch.tensor([t + 1 if n_blocks is None else n_blocks])
    return steps


def test_a_dead_end_is_charged_the_discounted_cost_of_the_unused_block_budget():
    from bbrl.features import FeatureSpec
    from bbrl.replay import TransitionReplay, compact

    g, d = 0.5, 8
    replay = TransitionReplay(16, 2, FeatureSpec(size=d), n_step=2, gamma=g, dead_end_cost=True)
    block = FeatureSpec(size=d).pixels_per_unit_area  # pixels of one unit block
    future = replay.dead_end_future(3)
    # three blocks left: (1 + γ + γ²) block masses spread evenly over the d x d image
    assert torch.allclose(future.sum(), torch.tensor(block * (1 + g + g**2)))
    assert torch.allclose(future, future[0, 0].expand(d, d))
    plain, _, _, _ = compact(fake_episode(3, d=d), n_step=2, gamma=g)
    charged, _, _, _ = compact(_dead_end(fake_episode(3, d=d), None), n_step=2, gamma=g, dead_end_future=future)
    extra = charged["target_image"][:, 0].float() - plain["target_image"][:, 0].float()
    # step 0 bootstraps from S_2 (not the end): unchanged; steps 1 and 2 reach the end after 2 and 1 steps
    assert torch.allclose(extra[0], torch.zeros(d, d))
    assert torch.allclose(extra[1], g**2 * future, atol=1e-3) and torch.allclose(extra[2], g * future, atol=1e-3)
    # a solved (or truncated) episode is not charged
    solved = fake_episode(3, d=d)
    for step in solved:
        step["next", "outcome"] = torch.tensor([1])
    same, _, _, _ = compact(solved, n_step=2, gamma=g, dead_end_future=future)
    assert torch.equal(same["target_image"], plain["target_image"])
    # through the buffer: the budget left is max_blocks - n_blocks at the end
    replay.add_episode(_dead_end(fake_episode(3, d=d), 3), version=0, max_blocks=6)
    stored = replay.buffer[2]["target_image"][0].float() - plain["target_image"][2, 0].float()
    assert torch.allclose(stored, g * replay.dead_end_future(3), atol=1e-3)


def test_n_step_windows_stop_before_the_first_exploratory_action_after_the_step():
    from bbrl.replay import compact, windows

    # 5 steps, n = 3, the action at step 2 was exploratory (not the greedy one), by hand:
    # t=0: steps 0, 1 greedy-consistent, step 2 explored -> window 2 (bootstrap from S_2, where greedy deviates)
    # t=1: step 2 explored -> window 1;  t=2: its own action may be exploratory -> 3;  t=3: 2 left;  t=4: 1 left
    explored = torch.tensor([False, False, True, False, False])
    assert windows(5, 3, explored).tolist() == [2, 1, 3, 2, 1]
    assert windows(5, 3).tolist() == [3, 3, 3, 2, 1]
    assert windows(5, 3, torch.ones(5, dtype=torch.bool)).tolist() == [1, 1, 1, 1, 1]  # every step explored
    g = 0.5
    data, greedy_next, _, _ = compact(fake_episode(5, d=8, explored=(2,)), n_step=3, gamma=g)
    t0, t1 = data["target_image"][0, 0].float(), data["target_image"][1, 0].float()
    assert t0[0, 0] == 1 and t0[0, 1] == g and t0.sum() == 1 + g  # φ(A0) + γ φ(A1): stops before A2
    assert t1.sum() == 1 and t1[0, 1] == 1  # φ(A1) alone
    assert data["discount"].tolist() == [g**2, g, g**3, g**2, g]
    assert data["next_state"][0, 0, 0] == 2 and data["next_state"][1, 0, 0] == 2  # both bootstrap from S_2
    # A' at S_2 is the greedy choice there (candidate 1, empty in this fake episode), not the explored action
    assert greedy_next[0].sum() == 0 and greedy_next[1].sum() == 0


def test_the_reach_channel_of_the_target_counts_each_reached_target_once_per_block_area():
    from bbrl.replay import compact

    steps = fake_episode(2)
    for t, step in enumerate(steps):
        step["candidate_reach"] = torch.tensor([1 if t == 1 else 0, 0, 0])
    data, _, _, _ = compact(steps, n_step=2, gamma=0.5)
    a = (4 / 10) ** 2  # pixels per unit block area at d = 4
    # step 0: its own block reaches nothing, the next (discounted by 0.5) reaches one target
    assert data["target_image"][0, 1].float().sum() == pytest.approx(0.5 * a, rel=1e-3)
    assert data["target_image"][1, 1].float().sum() == pytest.approx(a, rel=1e-3)
    assert data["action_reach"].tolist() == [0, 1]


def test_the_return_image_is_the_episodes_own_discounted_successor_features_to_its_end():
    from bbrl.replay import compact

    g, d = 0.5, 8
    data, _, _, _ = compact(fake_episode(3, d=d), n_step=1, gamma=g, returns=True)
    ret = data["return_image"][:, 0].float()  # step s lights pixel (0, s); by hand:
    assert ret[0, 0, :3].tolist() == [1.0, g, g * g] and ret[0].sum() == 1 + g + g * g
    assert ret[1, 0, :3].tolist() == [0.0, 1.0, g] and ret[2, 0, :3].tolist() == [0.0, 0.0, 1.0]
    assert not data["return_image"][:, 1].any()  # nothing reached
    assert "return_image" not in compact(fake_episode(3, d=d), n_step=1, gamma=g)[0].keys()
    # a dead end charged its unused budget: the charge is discounted by the steps to the end
    future = torch.full((d, d), 0.25)
    charged, _, _, _ = compact(_dead_end(fake_episode(3, d=d), None), n_step=1, gamma=g, dead_end_future=future,
                               returns=True)  # fmt: skip
    extra = charged["return_image"][:, 0].float() - data["return_image"][:, 0].float()
    for t in range(3):
        assert torch.allclose(extra[t], g ** (3 - t) * future, atol=1e-3)


def test_the_return_bound_raises_a_target_only_where_the_achieved_return_is_worth_more():
    gamma = 0.9
    b = batch([False, False])  # A lights (0, k), A' lights (1, k); Ψ = φ(A), so Y = φ(A) + 0.9 φ(A')
    field = torch.zeros(2, 2, 4, 4)
    field[:, 0, 3, 3] = 1.0  # only pixel (3, 3) counts
    field[:, 0, 1, :] = -1.0  # A' costs: <Y, w> = -0.9 for both samples
    returns = torch.zeros(2, 2, 4, 4)
    returns[0, 0, 3, 3] = 1.0  # worth +1 > -0.9: raised
    returns[1, 0, 1, :] = 1.0  # worth -4 < -0.9: kept
    b["reward_field"], b["return_image"] = field, returns
    plain = SuccessorFeatureLoss(ScaledAction(1.0), gamma=gamma)
    bound = SuccessorFeatureLoss(ScaledAction(1.0), gamma=gamma, return_bound=True)
    out = bound(b)
    assert float(out["raised"]) == pytest.approx(0.5)
    # sample 0 regresses onto G: errors 1 at (0, 0) and 1 at (3, 3); sample 1 onto Y: 0.9 at (1, 1)
    expected = ((1 + 1) + gamma**2) / (2 * 32)
    assert float(out["loss_sf"]) == pytest.approx(expected)
    assert float(plain(b)["loss_sf"]) == pytest.approx(2 * gamma**2 / (2 * 32))
    # a terminal transition's target is φ(A) alone; a bound worth more than that still raises it
    b["terminal"] = torch.tensor([True, True])
    assert float(bound(b)["raised"]) == pytest.approx(0.5)


def test_the_reach_count_loss_is_the_squared_error_of_the_discounted_targets_reached():
    a = (4 / 10) ** 2  # pixel mass of one target at d = 4
    b = batch([False])
    b["next_action_reach"] = torch.tensor([1.0])  # A' reaches a target: Y's reach channel holds 0.9 of one
    loss = SuccessorFeatureLoss(ScaledAction(1.0), gamma=0.9, reach_count_weight=0.5, reach_unit=a)
    out = loss(b)
    # Ψ(S, A) reaches nothing: the count is off by 0.9 targets -> 0.5 * 0.81
    assert float(out["loss_reach"]) == pytest.approx(0.5 * 0.81, rel=1e-4)
    assert "loss_reach" not in SuccessorFeatureLoss(ScaledAction(1.0), gamma=0.9)(b).keys()
