"""Policy files: a trained network travels alone (no buffer), and only to envs with its features."""

from dataclasses import asdict
from pathlib import Path

import pytest
import torch

from bbrl.env import AssemblyEnv
from bbrl.features import FeatureSpec
from bbrl.nets import SuccessorFeatures
from bbrl.policy import load_policy, save_policy
from bbrl.rollout import run_episode
from bbrl.tasks import benchmark

SHIPPED = Path(__file__).resolve().parents[1] / "outputs" / "reference" / "paper_protocol"


def test_a_saved_policy_loads_with_the_same_weights_and_refuses_other_features(tmp_path):
    cfg = {"widths": [4, 8], "bf16": False, "residual": True}
    net = SuccessorFeatures(**cfg)
    torch.nn.init.constant_(net.unet.head.bias, 0.25)
    path = save_policy(tmp_path / "policy.pt", net, cfg, asdict(FeatureSpec()), {"seed": 3})
    policy = load_policy(path, feature_spec=FeatureSpec())
    for a, b in zip(net.state_dict().values(), policy.net.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match=r"features.reach_bonus=8.0 \(here 1.0\)"):
        load_policy(path, feature_spec=FeatureSpec(reach_bonus=1.0))
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a bbrl policy"):
        load_policy(tmp_path / "other.pt")
    assert path.stat().st_size < 4 * 2**20


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_shipped_policy_loads_and_runs_a_task(seed):
    path = SHIPPED / f"seed{seed}" / "policy.pt"
    assert path.exists() and path.stat().st_size <= 4 * 2**20
    policy = load_policy(path, feature_spec=FeatureSpec())  # trained with today's default features
    env = AssemblyEnv([benchmark()[0]])
    r = run_episode(env, policy, 0)
    assert r.n_blocks >= 1 and r.outcome in ("solved", "dead_end", "max_blocks")


def test_a_policy_runs_in_the_precision_asked_for_with_its_own_weights(tmp_path):
    from bbrl.evaluate import checkpoint_precision

    cfg = {"widths": [4, 8], "bf16": True, "residual": True}
    net = SuccessorFeatures(**cfg)
    torch.nn.init.normal_(net.unet.head.weight, std=0.5, generator=torch.Generator().manual_seed(1))  # zero at init
    path = save_policy(tmp_path / "policy.pt", net, cfg, asdict(FeatureSpec()))
    assert load_policy(path).net.bf16 and load_policy(path, bf16=None).net.bf16  # as trained
    fp32 = load_policy(path, bf16=False).net
    assert not fp32.bf16
    for a, b in zip(net.state_dict().values(), fp32.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    g = torch.Generator().manual_seed(0)
    s, a, t = (torch.rand(3, 64, 64, generator=g), torch.rand(3, 64, 64, generator=g) > 0.9,
               torch.rand(3, 2, 64, 64, generator=g))  # fmt: skip
    with torch.no_grad():
        psi16, psi32 = load_policy(path).net(s, a, t), fp32(s, a, t)
    assert psi32.dtype == torch.float32 and 0 < (psi16 - psi32).abs().max() < 0.05 * psi32.abs().max()
    assert checkpoint_precision("trained") is None and checkpoint_precision(False) is False
    assert checkpoint_precision("true") is True
    with pytest.raises(ValueError, match="checkpoint_bf16 must be trained, auto, true or false, got 'half'"):
        checkpoint_precision("half")
