"""SuccessorFeatures: the reach support (the future reach lives only near a target; no reaching block is cut)
and the residual φ(S, A)."""

import math

import numpy as np
import pytest
import torch

from bbrl import features, nets
from bbrl import geometry as geo
from bbrl.features import FeatureSpec, rasterize, task_image
from bbrl.nets import SuccessorFeatures
from bbrl.tasks import Task
from bbrl.train import reach_support_level

SPEC = FeatureSpec()


def _nets(level):
    torch.manual_seed(0)
    free = SuccessorFeatures((4, 8), residual=True)
    torch.nn.init.normal_(free.unet.head.weight)  # a non-zero future, so that the mask has something to cut
    torch.nn.init.normal_(free.unet.head.bias)
    masked = SuccessorFeatures((4, 8), residual=True, reach_support=level)
    masked.load_state_dict(free.state_dict())
    return free, masked


def test_the_future_reach_is_kept_within_the_support_and_zero_outside():
    task = Task("one", ((1.0, 3.0),))
    xi = torch.from_numpy(task_image(task, SPEC))[None]
    level = reach_support_level(2.2, SPEC)
    free, masked = _nets(level)
    state, action = torch.zeros(1, 64, 64), torch.zeros(1, 64, 64, dtype=torch.bool)
    a, b = free(state, action, xi), masked(state, action, xi)
    # pixel centres within 2.2 block units of (1, 3): kept; the rest of the reach channel: 0
    xc, zc = SPEC.centres
    near = torch.from_numpy((xc[None, :] - 1.0) ** 2 + (zc[:, None] - 3.0) ** 2 <= 2.2**2)
    assert torch.equal(b[0, 0], a[0, 0])  # occupancy untouched
    assert torch.equal(b[0, 1][near], a[0, 1][near])
    assert bool((b[0, 1][~near] == 0).all()) and bool((a[0, 1][~near] != 0).any())


@pytest.mark.parametrize("shape", geo.SHAPE_NAMES)
def test_every_pixel_of_a_block_that_reaches_a_target_is_inside_the_support(shape):
    # targets on every vertex and edge midpoint of the block, at several angles: the worst cases
    level = reach_support_level(2.2, SPEC)
    verts = np.asarray(geo.SHAPES[shape].vertices)
    for theta in (0.0, math.pi / 6, math.pi / 2, math.pi):
        poly = geo.transform(verts, 0.3, 4.0, theta)
        points = np.concatenate([poly, (poly + np.roll(poly, -1, 0)) / 2])
        image = rasterize(poly[None], SPEC)[0]
        assert image.sum() > 20
        for tx, tz in points:
            field = task_image(Task("t", ((float(tx), float(tz)),)), SPEC)[1]
            assert bool((field[image] >= level).all()), (shape, theta, tx, tz)


def test_the_support_needs_the_field_target_channel_and_a_valid_radius():
    assert reach_support_level(0.0, SPEC) is None
    assert reach_support_level(2.0, SPEC) == pytest.approx(math.exp(-4.0 / 8.0))
    with pytest.raises(ValueError, match="target_channel=field"):
        reach_support_level(2.2, FeatureSpec(target_channel="marks"))
    with pytest.raises(ValueError, match="reach_support_radius"):
        reach_support_level(-1.0, SPEC)
    with pytest.raises(ValueError, match="reach_support"):
        SuccessorFeatures((4, 8), reach_support=1.5)


def test_an_untrained_residual_net_is_the_features_phi_with_the_reach_at_the_target():
    # reach_at="target": the residual's φ(S, A) puts the reach mass where the features put it, read
    # off ξ's target field (the unit square [0, 1]² reaching the target at its corner (1, 1)).
    task = Task("corner", ((1.0, 1.0),))
    xi = torch.from_numpy(task_image(task, SPEC))[None]
    action = torch.from_numpy(features.rasterize(np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])))
    net = SuccessorFeatures((4, 8), residual=True, reach_at="target")
    out = net(torch.zeros(1, 64, 64), action, xi, reach=torch.tensor([1]))
    assert torch.allclose(out, torch.from_numpy(features.action_features(action.numpy(), [1], xi[:, 1].numpy())))
    assert int((out[0, 1] > 0).sum()) == features.REACH_PIXELS
    spread = SuccessorFeatures((4, 8), residual=True)(torch.zeros(1, 64, 64), action, xi, reach=torch.tensor([1]))
    assert int((spread[0, 1] > 0).sum()) == int(action.sum())  # the default: over the whole block
    with pytest.raises(ValueError, match="reach_at must be one of"):
        SuccessorFeatures((4, 8), reach_at="pixels")


def _random_net(widths=(8, 16, 32, 64), bf16=True):
    torch.manual_seed(3)
    net = SuccessorFeatures(widths, bf16=bf16, residual=True)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.2)
    g = torch.Generator().manual_seed(4)
    state = torch.randint(0, 3, (5, 64, 64), generator=g).float()
    action = torch.rand(5, 64, 64, generator=g) > 0.9
    task = torch.rand(5, 2, 64, 64, generator=g)
    return net, (state, action, task)


def test_fused_inference_is_the_layers_own_arithmetic(monkeypatch):
    """Without autograd the bf16 net runs oneDNN's fused conv + ReLU (where the build has it: the pinned x86
    wheel does): the same values as the layers under bf16 autocast (bit for bit here), and within bf16
    rounding of the plain fp32 layers."""
    net, (state, action, task) = _random_net()
    calls = []
    fused_unet = nets.fused_unet
    monkeypatch.setattr(nets, "fused_unet", lambda unet, x, dtype: calls.append(len(x)) or fused_unet(unet, x, dtype))
    with torch.no_grad():
        fused = net(state, action, task)
    assert calls == ([5] if nets.FUSABLE else [])  # the no-autograd path is the fused one wherever it can be
    calls.clear()
    autocast = net(state, action, task)  # autograd on: the module path
    assert calls == []
    x = nets.stack_inputs(state, action, task)
    with torch.no_grad():
        exact = net.unet.float()(x) + net.phi(action, None, task)
    assert torch.equal(fused, autocast.detach())
    scale = float(exact.abs().max())
    assert scale > 1.0  # the random weights give the future a real magnitude
    assert float((fused - exact).abs().max()) < 0.05 * scale


def test_fp32_inference_is_fused_too_and_equals_the_fp32_layers(monkeypatch):
    """fp32 (``agent.bf16`` false, or ``auto`` on a CPU without native bf16) takes the fused path as well, with the
    plain fp32 layers' values (contiguous layout, autograd on) to float32 rounding."""
    net, (state, action, task) = _random_net(bf16=False)
    dtypes = []
    fused_unet = nets.fused_unet
    monkeypatch.setattr(nets, "fused_unet", lambda unet, x, dtype: dtypes.append(dtype) or fused_unet(unet, x, dtype))
    with torch.no_grad():
        fused = net(state, action, task)
    assert dtypes == ([torch.float32] if nets.FUSABLE else [])
    x = nets.stack_inputs(state, action, task).contiguous()
    layers = net.unet(x).detach() + net.phi(action, None, task)
    scale = float(layers.abs().max())
    assert scale > 1.0
    assert float((fused - layers).abs().max()) < 1e-5 * scale


def test_bf16_auto_follows_the_cpu_and_other_settings_are_refused(monkeypatch):
    """``auto`` is bf16 exactly where the CPU has AVX512-BF16 or AMX; true/false pass; a typo names the setting."""
    for avx, amx in ((False, False), (True, False), (False, True)):
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda v=avx: v, raising=False)
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda v=amx: v, raising=False)
        assert nets.native_bf16() is (avx or amx)
        assert nets.resolve_bf16("auto") is (avx or amx)
        assert nets.resolve_bf16(True) is True and nets.resolve_bf16("false") is False
    with pytest.raises(ValueError, match="agent.bf16 must be auto, true or false, got 'fast'"):
        nets.resolve_bf16("fast")
    with pytest.raises(ValueError, match="agent.bf16"):
        nets.resolve_bf16(1)


def test_fused_inference_reads_the_parameters_swapped_in_for_the_target_network():
    from tensordict import TensorDict

    net, (state, action, task) = _random_net((4, 8))
    other = TensorDict.from_module(net).clone()
    for p in other.values(True, True):
        p.mul_(-0.5)
    with torch.no_grad():
        before = net(state, action, task)
        with other.to_module(net):
            swapped = net(state, action, task)
        with other.to_module(net), torch.enable_grad():
            swapped_module_path = net(state, action, task).detach()
    assert torch.equal(swapped, swapped_module_path)
    assert not torch.allclose(swapped, before)


def test_an_action_that_ends_the_episode_has_no_future_with_or_without_autograd():
    """Ψ of an ending action is exactly φ(S, A); without autograd its U-Net call is skipped, the others unchanged."""
    net, (state, action, task) = _random_net((4, 8))
    ends = torch.tensor([True, False, True, False, False])
    reach = torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0])
    with torch.no_grad():
        fast = net(state, action, task, ends, reach)
        alone = torch.cat([net(state[i : i + 1], action[i : i + 1], task[i : i + 1]) for i in (1, 3, 4)])
    graph = net(state, action, task, ends, reach).detach()
    phi = net.phi(action, reach, task)
    assert torch.equal(fast[ends], phi[ends])
    assert torch.allclose(graph, fast, atol=1e-6)
    assert torch.allclose(fast[~ends] - phi[~ends], alone - net.phi(action[~ends], None, task[~ends]), atol=1e-6)
    assert float((fast[~ends] - phi[~ends]).abs().max()) > 0.1  # the live actions do have a future
