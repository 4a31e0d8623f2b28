"""Exact task variants: mirrored and shifted tasks keep their solutions (a symmetry of the physics)."""

import numpy as np
import pytest

from bbrl.config import physics_from
from bbrl.geometry import Block, Pose
from bbrl.tasks import Task, TaskError, benchmark, load_known_solutions
from bbrl.variants import solution_is_feasible, transform_block, transform_task, variants


def _physics():
    from hydra import compose, initialize_config_dir

    from bbrl.config import CONF_DIR, register

    register()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return physics_from(compose("config").env.physics)


def _vertex_set(poly):
    return sorted(map(tuple, np.round(poly, 9)))


@pytest.mark.parametrize("theta", [0.0, 30.0, 90.0, 180.0, 330.0])
def test_a_mirrored_block_is_the_mirror_image_of_the_block(theta):
    for shape in ("square", "trapezoid"):
        b = Block(shape, Pose(1.25, 2.0, theta))
        m = transform_block(b, "mirror")
        mirrored = b.polygon * [-1.0, 1.0]
        assert _vertex_set(m.polygon) == _vertex_set(mirrored)


def test_every_benchmark_solution_transformed_solves_the_transformed_task():
    physics = _physics()
    sols = load_known_solutions()
    tasks = benchmark()
    for transform in ("mirror", "shift+1", "shift-1"):
        kept, dropped = variants(tasks, transform, sols)
        assert len(kept) + len(dropped) == len(tasks)
        for v in kept:
            name = v.name.split("~")[0]
            if not sols.get(name):
                continue  # a task with no stored solution (none since t06's redesign)
            blocks = [transform_block(b, transform) for b in sols[name]]
            assert solution_is_feasible(v, blocks, physics), (transform, v.name)
    assert len(variants(tasks, "mirror", sols)[0]) == len(tasks)  # mirroring never leaves the space


def test_a_shift_that_leaves_the_space_is_refused_with_the_field():
    edge = Task("edge", ((4.6, 1.0),))
    with pytest.raises(TaskError, match="targets"):
        transform_task(edge, "shift+1")
    assert transform_task(edge, "shift-1").targets[0] == pytest.approx((3.6, 1.0))
    with pytest.raises(TaskError, match="tasks.transform"):
        transform_task(edge, "rotate")
