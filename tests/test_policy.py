"""Policy files: a trained network travels alone (no buffer), and only to envs with its features."""

from dataclasses import asdict

import pytest
import torch

from bbrl.features import FeatureSpec
from bbrl.nets import SuccessorFeatures
from bbrl.policy import load_policy, save_policy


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
