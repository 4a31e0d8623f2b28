import logging

import numpy as np
import pytest

from bbrl import geometry as geo
from bbrl.certify import stands
from bbrl.geometry import Block, Pose
from bbrl.tasks import load_known_solutions
from bbrl.world import DEFAULT_SETTINGS
from robot.drivers import DriverError, DryRunDriver, PickError, SimDriver


def _release_many(driver: SimDriver, n: int, pose: Pose) -> np.ndarray:
    """Release n squares at the same commanded pose, each in an emptied world; rows (dx, dtheta) of the release."""
    out = []
    for _ in range(n):
        driver.reset()
        driver.pick("square", 0)
        driver.place(pose)
        p = driver.last_released.pose
        out.append((p.x - pose.x, p.theta - pose.theta))
    return np.asarray(out)


def test_placement_noise_has_the_configured_mean_and_spread_in_x_and_theta():
    # Quasi-static release: the block is lowered to first contact, so z noise does not reach the release.
    n = 400
    d = SimDriver(noise_xz=0.02, noise_theta_deg=1.0, bias_xz=(0.03, -0.01), bias_theta_deg=0.5, seed=5)
    err = _release_many(d, n, Pose(0.0, 0.5, 0.0))
    se = np.array([0.02, 1.0]) / np.sqrt(n)
    assert np.all(np.abs(err.mean(0) - [0.03, 0.5]) < 4 * se)
    np.testing.assert_allclose(err.std(0), [0.02, 1.0], rtol=0.2)


def test_same_seed_gives_the_same_world_and_another_seed_does_not():
    def world(seed):
        d = SimDriver(seed=seed)
        for k, z in enumerate((0.5, 1.5, 2.5)):
            d.pick("square", k)
            d.place(Pose(1.0, z))
        return [p.block for p in d.world]

    assert world(3) == world(3)
    assert world(3) != world(4)


def test_exact_placements_rebuild_every_known_solution_as_the_engine_world_does():
    # The simulated cell is the engine world behind a driver: it must rebuild a stored solution exactly
    # when the world does (bbrl.certify.stands), and report the same step as fallen when it does not.
    for name, blocks in load_known_solutions().items():
        ok, fell_at = stands(blocks, DEFAULT_SETTINGS)
        if not ok:
            d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
            for k, b in enumerate(blocks[: fell_at + 1]):
                d.pick(b.shape, k)
                d.place(b.pose)
            assert d.fallen, f"{name}: the world drops step {fell_at + 1}, the driver does not"
            continue
        d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
        for k, b in enumerate(blocks):
            d.pick(b.shape, k)
            d.place(b.pose)
            assert d.fallen == (), f"{name}: exact block {k} made the world collapse"
        for p, b in zip(d.world, blocks, strict=True):
            assert abs(p.block.pose.x - b.pose.x) < 2e-3 and abs(p.block.pose.z - b.pose.z) < 2e-3, name


def test_released_block_is_lowered_onto_its_support_or_lifted_out_of_it():
    d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
    d.pick("square", 0)
    d.place(Pose(0.0, 0.5))
    d.pick("square", 1)
    d.place(Pose(0.2, 1.7))  # commanded 0.2 above the support: lowered to contact
    assert d.true_block(1).pose.z == pytest.approx(1.5, abs=1e-3)
    d.pick("trapezoid", 2)
    top = d.true_block(1).polygon[:, 1].max()
    z_centroid = -geo.SHAPES["trapezoid"].vertices[:, 1].min()
    d.place(Pose(0.2, top + z_centroid - 0.02))  # commanded 0.02 into the support: released on it
    assert d.true_block(2).polygon[:, 1].min() == pytest.approx(top, abs=1e-3)
    assert d.fallen == ()


def test_block_released_tilted_comes_to_lie_flush_on_its_support():
    d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0, bias_theta_deg=1.5)
    d.pick("square", 0)
    d.place(Pose(0.0, 0.5))
    d.pick("square", 1)
    d.place(Pose(0.0, 1.5))
    for marker_id, floor in ((0, 0.0), (1, 1.0)):
        b = d.true_block(marker_id)
        assert b.pose.theta == pytest.approx(0.0, abs=0.05)
        assert b.polygon[:, 1].min() == pytest.approx(floor, abs=2e-3)
    assert d.fallen == ()


def test_block_beyond_its_support_edge_falls_off_and_is_reported():
    d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
    d.pick("square", 0)
    d.place(Pose(0.0, 0.5))
    d.pick("square", 1)
    d.place(Pose(0.7, 1.5))  # centroid 0.2 past the edge of its support
    assert d.fallen == (1,)
    fell, base = d.true_block(1), d.true_block(0)
    assert abs(base.pose.x) < 0.15 and abs(base.pose.theta) < 10.0  # the base may be nudged, not toppled
    assert fell.pose.z < 1.2  # it came down beside the base
    assert geo.separation(fell.polygon[None], base.polygon[None])[0, 0] > -2e-3


def test_pick_failures_follow_the_configured_probability_and_are_pick_errors():
    d = SimDriver(pick_failure_prob=0.3, seed=11)
    failures = 0
    for _ in range(1000):
        try:
            d.pick("square", 0)
            d._held = None  # drop it again without placing
        except PickError:
            failures += 1
    assert 0.3 - 4 * np.sqrt(0.21 / 1000) < failures / 1000 < 0.3 + 4 * np.sqrt(0.21 / 1000)


def test_sim_driver_enforces_pick_before_place():
    d = SimDriver()
    with pytest.raises(DriverError, match="holds no block"):
        d.place(Pose(0.0, 0.5))
    d.pick("square", 0)
    with pytest.raises(DriverError, match="already holds"):
        d.pick("square", 1)
    with pytest.raises(ValueError, match="unknown shape"):
        SimDriver().pick("triangle", 0)


def test_dry_run_logs_every_command_and_moves_nothing(caplog):
    d = DryRunDriver()
    with caplog.at_level(logging.INFO, logger="robot.drivers"):
        d.pick("square", 2)
        d.place(Pose(1.0, 0.5, 0.0), approach=(0.0, 1.0))
        d.retreat()
        d.home()
    assert [c["command"] for c in d.commands] == ["pick", "place", "retreat", "home"]
    assert d.commands[1] == {"command": "place", "x": 1.0, "z": 0.5, "theta": 0.0, "approach": (0.0, 1.0)}
    assert sum("dry run: would send" in r.message for r in caplog.records) == 4
    assert not d.moves_blocks
    assert [p.block for p in d.world] == [Block("square", Pose(1.0, 0.5, 0.0))]  # as commanded
