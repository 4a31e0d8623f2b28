"""Image features: the rasterisation rule, ψ, ξ, ρ and the reward, against hand values and shapely."""

import numpy as np
import pytest
import shapely

from bbrl import features
from bbrl.features import FeatureSpec, rasterize, reward_field, rewards, state_image, task_image
from bbrl.geometry import Block, Pose
from bbrl.tasks import Obstacle, Task

SPEC = FeatureSpec()


def square(x, z):
    return Block("square", Pose(x, z)).polygon


def test_unit_square_on_the_floor_covers_the_hand_computed_pixels():
    # pixel centres x = -5 + (j + .5) * 10/64 in [-0.5, 0.5] <=> j = 29..34; z in [0, 1] <=> i = 58..63
    img = rasterize(square(0.0, 0.5)[None])[0]
    rows, cols = np.nonzero(img)
    assert img.sum() == 36
    assert set(rows) == set(range(58, 64)) and set(cols) == set(range(29, 35))


def test_rasterisation_matches_shapely_pixel_centre_containment():
    rng = np.random.default_rng(0)
    shapes = rng.choice(["square", "trapezoid"], size=100)
    poses = rng.uniform([-5, 0, 0], [5, 10, 360], size=(100, 3))
    polys = np.stack([Block(s, Pose(*p)).polygon for s, p in zip(shapes, poses, strict=True)])
    img = rasterize(polys)
    xc, zc = SPEC.centres
    pts = shapely.points(*np.meshgrid(xc, zc))
    for k in range(len(polys)):
        truth = shapely.covers(shapely.Polygon(polys[k]), pts)
        assert np.array_equal(img[k], truth)


def test_state_image_is_the_sum_of_block_images():
    polys = np.stack([square(0.0, 0.5), square(1.0, 0.5), square(0.5, 1.5)])
    psi = state_image(polys)
    assert np.array_equal(psi, rasterize(polys).sum(0))
    assert psi.max() == 1.0  # touching blocks on the half-unit lattice share no pixel


def test_task_image_channels_hold_obstacles_and_targets():
    task = Task("t", ((2.0, 3.0),), (Obstacle(-2.0, 0.5, 1.0),))
    marks = task_image(task, FeatureSpec(target_channel="marks"))
    assert marks.shape == (2, 64, 64)
    xc, zc = -5 + (np.arange(64) + 0.5) * 10 / 64, 10 - (np.arange(64) + 0.5) * 10 / 64
    obstacle = shapely.box(-2.5, 0.0, -1.5, 1.0)  # the obstacle's square, by hand
    assert np.array_equal(marks[0], shapely.covers(obstacle, shapely.points(*np.meshgrid(xc, zc))))
    assert marks[0].sum() == 36  # 6 x 6 pixel centres in it
    i, j = int((10 - 3.0) / SPEC.pitch), int((2.0 + 5) / SPEC.pitch)
    assert marks[1, i, j] == 1.0 and marks[1].sum() == 9  # a 3 x 3 square around the target pixel
    field = task_image(task)  # default: the smooth target field, peak 1 next to the target
    assert np.array_equal(field[0], marks[0])
    assert field[1].max() == pytest.approx(1.0, abs=0.01) and np.unravel_index(field[1].argmax(), (64, 64)) == (i, j)


def test_the_target_field_is_the_nearest_targets_gaussian():
    # A target on the centre of pixel (31, 32) (x = 0.078125, z = 5.078125); sigma = 2 block units.
    g = features.target_field(Task("t", ((0.078125, 5.078125),)))
    assert g[31, 32] == pytest.approx(1.0)
    assert g[31, 44] == pytest.approx(0.6443887, abs=1e-6)  # 12 pixels = 1.875 to the right: exp(-1.875^2 / 8)
    assert g[34, 32] == pytest.approx(0.9729079, abs=1e-6)  # 3 pixels = 0.46875 below
    two = Task("t", ((-2.5, 3.0), (2.5, 3.0)))
    one = Task("t", ((-2.5, 3.0),))
    g2, g1 = features.target_field(two), features.target_field(one)
    assert g2.max() <= 1.0
    xc, zc = SPEC.centres
    left = xc < 0
    assert np.allclose(g2[:, left], g1[:, left])  # on the left half the left target alone (a max, not a sum)


def test_reward_field_peaks_at_the_target_and_charges_C_far_away():
    task = Task("t", ((0.0, 5.0),))
    rho = reward_field(task)[0] * SPEC.pixels_per_unit_area
    xc, zc = SPEC.centres
    i, j = np.unravel_index(np.argmax(rho), rho.shape)
    assert abs(xc[j]) < SPEC.pitch and abs(zc[i] - 5.0) < SPEC.pitch
    assert rho.max() == pytest.approx(1.0 - SPEC.cost, abs=0.01)
    # The bottom-left pixel centre (-4.921875, 0.078125) is 6.96 from the target: G = 0.0023, rho = G - 1.
    assert rho[-1, 0] == pytest.approx(-0.9976567, abs=1e-5)
    assert (rho <= 1e-6).all()  # C = 1: no placement ever earns a positive reward


def test_reward_is_the_inner_product_of_action_image_and_reward_field():
    task = Task("t", ((0.0, 2.5),))
    poly = square(0.0, 2.0)
    w = reward_field(task)
    rho = w[0]
    xc, zc = SPEC.centres
    inside = shapely.covers(shapely.Polygon(poly), shapely.points(*np.meshgrid(xc, zc)))
    assert rewards(rasterize(poly[None]), rho)[0] == pytest.approx(float(rho[inside].sum()), rel=1e-5)
    assert rewards(rasterize(poly[None]), w)[0] == pytest.approx(float(rho[inside].sum()), rel=1e-5)  # no reach
    # reaching one target adds B, in numpy and torch, and equals <phi(S, A), w> over both channels
    img = rasterize(poly[None])
    assert rewards(img, w, [1])[0] == pytest.approx(float(rho[inside].sum()) + SPEC.reach_bonus, rel=1e-5)
    phi = features.action_features(img, [1])
    assert float((phi * w).sum()) == pytest.approx(float(rho[inside].sum()) + SPEC.reach_bonus, rel=1e-5)
    import torch

    t = rewards(torch.from_numpy(img), torch.from_numpy(w), torch.tensor([1.0]))
    assert float(t[0]) == pytest.approx(float(rho[inside].sum()) + SPEC.reach_bonus, rel=1e-5)


def test_the_reach_channel_spreads_one_block_area_per_target_over_the_block():
    img = rasterize(np.stack([square(0.0, 2.0), square(2.0, 0.5)]))
    phi = features.action_features(img, [2, 0])
    a = SPEC.pixels_per_unit_area
    assert phi.shape == (2, 2, SPEC.size, SPEC.size)
    assert phi[0, 1].sum() == pytest.approx(2 * a, rel=1e-5) and not phi[1, 1].any()
    assert np.array_equal(phi[0, 1] > 0, img[0])  # on the block's own pixels
    assert np.array_equal(phi[:, 0], img.astype(np.float32))
    w = reward_field(Task("t", ((0.0, 2.5),)))
    assert np.allclose(w[1], SPEC.reach_bonus / a)  # B / a everywhere


def test_placing_a_block_beside_a_target_before_reaching_it_never_pays():
    # The documented choice of sigma and C: hovering next to a target must not beat reaching it.
    gamma = 0.9
    task = Task("t", ((0.0, 2.5),))
    rho = reward_field(task)
    beside = rewards(rasterize(square(0.0, 1.49)[None]), rho)[0]  # just below, not touching it
    reach = rewards(rasterize(square(0.5, 2.0)[None]), rho)[0]  # touches it at a corner
    assert beside + gamma * reach <= reach


def test_feature_spec_validates_its_parameters():
    with pytest.raises(ValueError, match="sigma"):
        FeatureSpec(sigma=0)
    with pytest.raises(ValueError, match="cost"):
        FeatureSpec(cost=-1)


def test_torch_and_numpy_rewards_agree():
    import torch

    task = Task("t", ((0.0, 2.5),))
    imgs = rasterize(np.stack([square(0.0, 0.5), square(0.0, 1.5)]))
    rho = reward_field(task)
    assert np.allclose(features.rewards(torch.from_numpy(imgs), torch.from_numpy(rho)).numpy(), rewards(imgs, rho))


def test_reach_at_target_puts_the_mass_on_the_block_pixels_nearest_the_target():
    # The unit square [0, 1]² reaches the target at its corner (1, 1). Pixel (i, j) has its centre at
    # x = -5 + (j + 1/2) p, z = 10 - (i + 1/2) p (p = 10/64): the block's pixels are i = 58..63,
    # j = 32..37, and the four nearest (1, 1), by hand: (58, 37) at (0.859, 0.859), d² 0.040;
    # (58, 36) and (59, 37), 0.108; (59, 36), 0.176 (next: (58, 35) and (60, 37), 0.225).
    task = Task("t", ((1.0, 1.0),))
    img = rasterize(square(0.5, 0.5)[None])
    field = features.target_field(task, SPEC)
    a = SPEC.pixels_per_unit_area
    phi = features.action_features(img, [1], field[None])
    expected = np.zeros((SPEC.size, SPEC.size), np.float32)
    for i, j in ((58, 37), (58, 36), (59, 37), (59, 36)):
        expected[i, j] = a / 4
    assert np.allclose(phi[0, 1], expected)
    assert np.array_equal(phi[0, 0], img[0].astype(np.float32))  # occupancy unchanged
    # the same reward as the spread reach channel (w's reach channel is constant), in numpy and torch
    w = reward_field(task)
    spread = features.action_features(img, [1])
    assert float((phi * w).sum()) == pytest.approx(float((spread * w).sum()), rel=1e-6)
    import torch

    t = features.action_features(torch.from_numpy(img), torch.tensor([1]), torch.from_numpy(field)[None])
    assert torch.allclose(t[0, 1], torch.from_numpy(expected))
    # no reach, no mass; two targets reached: twice the mass on the same pixels
    assert not features.action_features(img, [0], field[None])[0, 1].any()
    assert np.allclose(features.action_features(img, [2], field[None])[0, 1], 2 * expected)


def test_reach_at_is_validated_and_needs_the_target_field():
    assert FeatureSpec(reach_at="target").reach_at == "target"
    with pytest.raises(ValueError, match="reach_at must be one of"):
        FeatureSpec(reach_at="pixels")
    with pytest.raises(ValueError, match="needs target_channel='field'"):
        FeatureSpec(reach_at="target", target_channel="marks")
