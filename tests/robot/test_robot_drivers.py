import logging

import numpy as np
import pytest

from bbrl import geometry as geo
from bbrl.geometry import Block, Pose
from bbrl.search import load_known_solutions
from robot.drivers import DriverError, DryRunDriver, PickError, SimDriver


def _land_many(driver: SimDriver, n: int, pose: Pose) -> np.ndarray:
    """Land n squares at the same commanded pose, each in an emptied world; rows (dx, dz, dtheta)."""
    out = []
    for _ in range(n):
        driver.reset()
        driver.pick("square", 0)
        driver.place(pose)
        p = driver.true_block(0).pose
        out.append((p.x - pose.x, p.z - pose.z, p.theta - pose.theta))
    return np.asarray(out)


def test_placement_noise_has_the_configured_mean_and_spread():
    n = 2000
    d = SimDriver(
        noise_xz=0.02,
        noise_theta_deg=1.0,
        bias_xz=(0.03, -0.01),
        bias_theta_deg=0.5,
        settle=False,
        collapse=False,
        seed=5,
    )
    err = _land_many(d, n, Pose(0.0, 3.0, 0.0))
    se = np.array([0.02, 0.02, 1.0]) / np.sqrt(n)
    assert np.all(np.abs(err.mean(0) - [0.03, -0.01, 0.5]) < 4 * se)
    np.testing.assert_allclose(err.std(0), [0.02, 0.02, 1.0], rtol=0.08)
    assert abs(np.corrcoef(err[:, 0], err[:, 1])[0, 1]) < 0.1


def test_same_seed_gives_the_same_world_and_another_seed_does_not():
    a = _land_many(SimDriver(seed=3, settle=False), 20, Pose(1.0, 0.5))
    b = _land_many(SimDriver(seed=3, settle=False), 20, Pose(1.0, 0.5))
    c = _land_many(SimDriver(seed=4, settle=False), 20, Pose(1.0, 0.5))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    d = SimDriver(seed=3, settle=False)
    d.seed(4)
    np.testing.assert_array_equal(_land_many(d, 20, Pose(1.0, 0.5)), c)


def test_exact_placements_rebuild_every_known_solution_without_collapse():
    for name, blocks in load_known_solutions().items():
        d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
        for k, b in enumerate(blocks):
            d.pick(b.shape, k)
            d.place(b.pose)
            assert d.fallen == (), f"{name}: exact block {k} made the world collapse"
        assert [p.block for p in d.world] == blocks, name


def test_released_block_settles_onto_its_support():
    d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
    d.pick("square", 0)
    d.place(Pose(0.0, 0.5))
    d.pick("square", 1)
    d.place(Pose(0.2, 1.7))  # released 0.2 above the support: drops
    assert d.true_block(1).pose.z == pytest.approx(1.5, abs=1e-6)
    d.pick("trapezoid", 2)
    top = d.true_block(1).polygon[:, 1].max()
    z_centroid = -geo.SHAPES["trapezoid"].vertices[:, 1].min()
    d.place(Pose(0.2, top + z_centroid - 0.02))  # released 0.02 into the support: lifted out of it
    assert d.true_block(2).polygon[:, 1].min() == pytest.approx(top, abs=1e-6)


def test_block_released_tilted_pivots_until_it_lies_flush_on_its_support():
    d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0, bias_theta_deg=1.5)
    d.pick("square", 0)
    d.place(Pose(0.0, 0.5))
    d.pick("square", 1)
    d.place(Pose(0.0, 1.5))
    for marker_id, floor in ((0, 0.0), (1, 1.0)):
        b = d.true_block(marker_id)
        assert b.pose.theta == pytest.approx(0.0, abs=1e-6)
        assert b.polygon[:, 1].min() == pytest.approx(floor, abs=1e-6)
    assert d.fallen == ()


def test_block_beyond_its_support_edge_falls_to_the_floor_beside_the_structure():
    d = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
    d.pick("square", 0)
    d.place(Pose(0.0, 0.5))
    d.pick("square", 1)
    d.place(Pose(0.7, 1.5))  # centroid 0.2 past the edge of its support
    assert d.fallen == (1,)
    fell, base = d.true_block(1), d.true_block(0)
    assert base.pose == Pose(0.0, 0.5, 0.0)
    assert fell.pose.z == pytest.approx(0.5) and fell.pose.theta == 0.0
    assert fell.pose.x - 0.7 >= 1.0  # shifted sideways, away from the structure
    assert geo.separation(fell.polygon[None], base.polygon[None])[0, 0] > 0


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
