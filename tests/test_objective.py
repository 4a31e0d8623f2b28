"""The objective check: under the default reward, solving beats every failure the return-maximising search finds."""

import numpy as np
import pytest

from bbrl import features
from bbrl.assembly import Physics
from bbrl.config import CONF_DIR, features_from, physics_from, register
from bbrl.features import FeatureSpec
from bbrl.geometry import Block, Pose
from bbrl.objective import MAX_BLOCKS, SOLVED, search, trajectory_return
from bbrl.tasks import Task, benchmark

register()


def _defaults():
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config")
    return features_from(cfg.features), physics_from(cfg.env.physics), float(cfg.agent.gamma)


def test_the_return_of_a_trajectory_is_the_discounted_sum_of_field_costs_and_reach_bonuses():
    spec = FeatureSpec(reach_bonus=5.0)
    task = Task("t", ((0.0, 1.0),), max_blocks=3)  # the target is the top edge of a floor square at x = 0
    blocks = [Block("square", Pose(2.0, 0.5, 0.0)), Block("square", Pose(0.0, 0.5, 0.0))]
    rho = features.reward_field(task, spec)[0]
    r = [float(features.rewards(features.rasterize(b.polygon[None], spec), rho)[0]) for b in blocks]
    # by hand: the first block reaches nothing, the second reaches the one target (+B), discounted by gamma
    assert trajectory_return(task, blocks, spec, 0.5) == pytest.approx(r[0] + 0.5 * (r[1] + 5.0), rel=1e-6)


def test_a_single_target_task_by_hand_solving_in_one_block_is_the_optimum():
    spec, physics = FeatureSpec(reach_bonus=8.0), Physics()
    task = Task("t", ((0.0, 1.0),), max_blocks=3)
    row = search(task, physics, spec, 0.9, width=8)
    assert row.best_solve is not None and row.best_solve.outcome == SOLVED and len(row.best_solve.blocks) == 1
    # the best failure places three blocks, none on the target: three negative rewards
    assert row.best_fail is not None and row.best_fail.outcome == MAX_BLOCKS and row.best_fail.ret < 0
    assert row.margin > 8.0 * 0.9


@pytest.mark.parametrize("name", ["t03_twin_columns", "t07_twin_towers", "t11_hook", "t14_double_bridge"])
def test_with_the_default_reward_solving_beats_the_best_failure_by_a_clear_margin(name):
    # the four tasks with the smallest margins in outputs/reference/objective/default.json
    spec, physics, gamma = _defaults()
    task = next(t for t in benchmark() if t.name == name)
    row = search(task, physics, spec, gamma, width=16)
    assert row.margin is not None and row.margin >= 1.0, (name, row.as_dict()["margin"])


def test_with_the_field_alone_the_check_finds_that_failing_pays_on_the_twin_towers():
    # the paper's rho without the reach channel (B = 0): the search finds a failure better than solving
    spec, physics, gamma = _defaults()
    task = next(t for t in benchmark() if t.name == "t07_twin_towers")
    row = search(task, physics, FeatureSpec(**{**spec.__dict__, "reach_bonus": 0.0}), gamma, width=16)
    assert row.margin is not None and row.margin < 0
    assert np.isfinite(row.best_fail.ret)
