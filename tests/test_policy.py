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
