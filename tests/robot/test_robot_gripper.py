from pathlib import Path

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf
from scipy.spatial import ConvexHull

from bbrl import geometry as geo
from bbrl.geometry import Block, Pose
from robot.gripper import Gripper, swept_separation, wrist_turn

ROOT = Path(__file__).resolve().parents[2]


def _gripper(**parts):
    return Gripper(50.0, {"square": parts, "trapezoid": parts})


def test_gripper_parts_are_converted_from_mm_to_block_units_and_turn_with_the_block():
    g = _gripper(flange=[[-45, 75], [45, 75], [45, 95], [-45, 95]])
    (part,) = g.parts["square"]
    assert part.name == "flange"
    np.testing.assert_allclose(part.polygon, [[-0.9, 1.5], [0.9, 1.5], [0.9, 1.9], [-0.9, 1.9]])
    # a trapezoid turned by 90 degrees turns its tool by 90: the flange now lies to the -x side
    ((_, placed),) = g.outlines("trapezoid", np.array([[1.0, 2.0, 90.0]]))
    np.testing.assert_allclose(placed[0], [[-0.5, 1.1], [-0.5, 2.9], [-0.9, 2.9], [-0.9, 1.1]], atol=1e-12)
    # a square at 100 degrees is held at a 10 degree turn (its 90 degree symmetry)
    assert wrist_turn(np.array([100.0, -170.0, 45.0]), 90.0).tolist() == pytest.approx([10.0, 10.0, -45.0])
    assert wrist_turn(np.array([240.0]), 360.0).tolist() == pytest.approx([-120.0])


def test_a_part_given_clockwise_is_turned_counter_clockwise():
    g = _gripper(cup=[[-15, -15], [-15, 15], [15, 15], [15, -15]])
    assert geo.polygon_area(g.parts["square"][0].polygon) == pytest.approx(0.36)


@pytest.mark.parametrize(
    ("tools", "message"),
    [
        ({"square": {}}, r"no tool for shape\(s\) \['trapezoid'\]"),
        ({"square": {}, "trapezoid": {}, "hexagon": {}}, "unknown shape"),
        ({"square": {"cup": [[0, 0], [1, 0]]}, "trapezoid": {}}, r"gripper.tools.square.cup: expected at least 3"),
        (
            {"square": {}, "trapezoid": {"body": [[0, 0], [40, 0], [20, 5], [40, 40], [0, 40]]}},
            "gripper.tools.trapezoid.body: the polygon is not convex",
        ),
        ({"square": {"cup": [[0, 0], [1, 1], [2, 2]]}, "trapezoid": {}}, "no area"),
        ({"square": {"cup": "wide"}, "trapezoid": {}}, "gripper.tools.square.cup"),
    ],
)
def test_bad_gripper_data_is_a_clear_error_naming_the_part(tools, message):
    with pytest.raises(ValueError, match=message):
        Gripper(50.0, tools)


def test_a_nonpositive_block_size_is_refused():
    with pytest.raises(ValueError, match="block_size_mm must be positive"):
        Gripper(0.0, {"square": {}, "trapezoid": {}})


def test_swept_separation_equals_the_separation_of_the_swept_hull():
    rng = np.random.default_rng(0)
    shapes = list(geo.SHAPES)
    for _ in range(200):
        a = Block(shapes[rng.integers(2)], Pose(*rng.uniform(-1, 1, 2), rng.uniform(0, 360))).polygon
        b = Block(shapes[rng.integers(2)], Pose(*rng.uniform(-1.5, 1.5, 2), rng.uniform(0, 360))).polygon
        shift = rng.uniform(-2, 2, 2)
        pts = np.concatenate([a, a + shift])
        hull = pts[ConvexHull(pts).vertices]  # counter-clockwise
        truth = geo.separation(hull[None], b[None])[0, 0]
        assert swept_separation(a[None], shift, b[None])[0, 0] == pytest.approx(truth, abs=1e-12)
        # no motion: the plain separation of the two polygons
        assert swept_separation(a[None], np.zeros(2), b[None])[0, 0] == pytest.approx(
            geo.separation(a[None], b[None])[0, 0], abs=1e-12
        )


def test_a_block_lowered_past_a_neighbour_it_would_clip_has_the_hand_computed_penetration():
    # unit square lowered from z = 3.5 to z = 0.5 at x = 0; a square at (0.8, 2.0) overlaps its column by 0.2
    held = Block("square", Pose(0.0, 3.5)).polygon
    other = Block("square", Pose(0.8, 2.0)).polygon
    assert swept_separation(held[None], np.array([0.0, -3.0]), other[None])[0, 0] == pytest.approx(-0.2)
    # the same neighbour at x = 1.1 leaves a gap of 0.1
    far = Block("square", Pose(1.1, 2.0)).polygon
    assert swept_separation(held[None], np.array([0.0, -3.0]), far[None])[0, 0] == pytest.approx(0.1)


def test_the_shipped_gripper_reaches_the_block_layer_only_with_a_cup_inside_both_blocks():
    g = instantiate(OmegaConf.load(ROOT / "conf/env/robot.yaml").backend.safety.gripper, _convert_="all")
    assert {s: [p.name for p in parts] for s, parts in g.parts.items()} == {"square": ["cup"], "trapezoid": ["cup"]}
    for shape in geo.SHAPES:
        cup = g.parts[shape][0].polygon
        block = geo.SHAPES[shape].vertices
        # every cup vertex is inside the block: positive distance to each face line
        f = geo.faces(block[None])
        inside = np.einsum("fc,vc->vf", f.normal[0], cup) - np.einsum("fc,fc->f", f.normal[0], f.start[0])
        assert (inside < 0).all(), shape
