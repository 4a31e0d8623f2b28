import math
from pathlib import Path

import numpy as np
import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from bbrl.geometry import TRAPEZOID_HEIGHT, Block, Pose
from bbrl.stability import ContactModel
from bbrl.tasks import load_known_solutions, task_by_name
from robot.gripper import Gripper
from robot.safety import Safety, SafetyError

ROOT = Path(__file__).resolve().parents[2]

SQ = "square"


def test_blocks_leaving_the_workspace_are_rejected_with_the_reason():
    s = Safety()
    s.check_pose(SQ, Pose(4.5, 0.5))  # touching the wall is fine
    with pytest.raises(SafetyError, match=r"outside the workspace x \[-5, 5\]"):
        s.check_pose(SQ, Pose(4.6, 0.5))
    with pytest.raises(SafetyError, match="outside the workspace"):
        s.check_pose(SQ, Pose(0.0, 0.3))  # below the floor
    with pytest.raises(SafetyError, match="not finite"):
        s.check_pose(SQ, Pose(math.nan, 0.5))
    with pytest.raises(SafetyError, match="max_approach_z"):
        Safety(max_approach_z=5.0).check_pose(SQ, Pose(0.0, 4.6))


def test_pick_of_an_unknown_shape_a_reference_id_or_a_used_id_is_rejected():
    s = Safety()
    with pytest.raises(SafetyError, match="unknown shape"):
        s.check_pick("triangle", 0)
    with pytest.raises(SafetyError, match="not a block id"):
        s.check_pick(SQ, 40)
    with pytest.raises(SafetyError, match="already on a placed block"):
        s.check_pick(SQ, 3, used_ids=[0, 3])


def test_vertical_approach_is_chosen_when_nothing_is_in_the_way():
    s = Safety(approach_height=1.0)
    placed = [Block(SQ, Pose(0.0, 0.5)), Block(SQ, Pose(1.0, 0.5))]
    assert s.plan_approach(SQ, Pose(0.0, 1.5), placed) == pytest.approx((0.0, 1.0))
    # Lowered between two flush neighbours, touching both: still clear.
    assert s.plan_approach(SQ, Pose(2.0, 0.5), [*placed, Block(SQ, Pose(3.0, 0.5))]) == pytest.approx((0.0, 1.0))


def test_approach_under_an_overhang_is_tilted_or_rejected():
    s = Safety(approach_height=1.5)
    overhang = [Block(SQ, Pose(0.0, 0.5)), Block(SQ, Pose(0.0, 1.5)), Block(SQ, Pose(0.6, 2.5))]
    # Straight down onto the floor beside the column would pass through the overhanging block 2.
    dx, dz = s.plan_approach(SQ, Pose(1.5, 0.5), overhang)
    assert dx > 0 and dz > 0  # comes in from the +x side
    with pytest.raises(SafetyError, match=r"no clear approach .* in the way: \+0°: block 2"):
        Safety(approach_height=1.5, approach_angles_deg=(0.0,)).plan_approach(SQ, Pose(1.5, 0.5), overhang)


def test_every_known_solution_passes_the_pre_command_checks():
    s = Safety()
    for name, blocks in load_known_solutions().items():
        for k, b in enumerate(blocks):
            s.check_command(b, k, blocks[:k], list(range(k)))  # raises on failure
        assert name


def test_a_previously_placed_block_that_moved_is_a_collapse():
    s = Safety(move_threshold=0.15)
    before = {0: Block(SQ, Pose(0.0, 0.5)), 1: Block(SQ, Pose(0.0, 1.5))}
    small = {0: Block(SQ, Pose(0.02, 0.5)), 1: Block(SQ, Pose(0.03, 1.5)), 2: Block(SQ, Pose(0.0, 2.5))}
    assert not s.detect_collapse(before, small).collapsed
    moved = {**small, 1: Block(SQ, Pose(1.6, 0.5))}
    report = s.detect_collapse(before, moved)
    assert report.collapsed and set(report.moved) == {1}
    assert report.moved[1] == pytest.approx(math.hypot(1.6, 1.0))
    assert "block 1" in report.reason
    # A marker that was not seen keeps its old pose and cannot count as moved.
    assert not s.detect_collapse(before, small, missed=[1]).collapsed


def test_a_block_that_turned_is_a_collapse_but_a_symmetric_quarter_turn_is_not():
    s = Safety(turn_threshold_deg=10.0)
    before = {0: Block(SQ, Pose(0.0, 0.5, 0.0))}
    assert not s.detect_collapse(before, {0: Block(SQ, Pose(0.0, 0.5, 90.0))}).collapsed
    assert s.detect_collapse(before, {0: Block(SQ, Pose(0.0, 0.5, 30.0))}).collapsed


def test_a_new_block_far_from_its_command_is_a_collapse():
    s = Safety()
    command = {1: Block(SQ, Pose(0.7, 1.5))}
    fell = {0: Block(SQ, Pose(0.0, 0.5)), 1: Block(SQ, Pose(2.2, 0.5))}
    report = s.detect_collapse({0: fell[0]}, fell, commanded=command)
    assert report.collapsed and set(report.moved) == {1}


def test_an_observed_structure_that_cannot_stand_is_a_collapse():
    s = Safety()
    # The upper square's centroid is 0.2 past its support's edge: not stable by RBE.
    observed = {0: Block(SQ, Pose(0.0, 0.5)), 1: Block(SQ, Pose(0.7, 1.5))}
    report = s.detect_collapse({0: observed[0]}, observed)
    assert report.collapsed and report.stable is False and report.moved == {}
    assert "not stable" in report.reason
    # Overlapping observations are impossible: reported as invalid, not stable.
    overlap = {0: Block(SQ, Pose(0.0, 0.5)), 1: Block(SQ, Pose(0.5, 0.5))}
    report = s.detect_collapse({0: overlap[0]}, overlap)
    assert report.collapsed and report.status.startswith("invalid: polygons 0 and 1 overlap")


def test_tolerant_contact_accepts_a_slightly_noisy_but_standing_structure():
    s = Safety(contact=ContactModel(tol=0.03, angle_tol_deg=3.0))
    noisy = {0: Block(SQ, Pose(0.01, 0.5, 0.5)), 1: Block(SQ, Pose(-0.02, 1.515, -0.8))}
    report = s.detect_collapse({0: noisy[0]}, noisy)
    assert not report.collapsed and report.stable


# --- the whole commanded path, with a gripper that reaches the block layer from above ---------------
# An L-shaped tool over a square held at theta = 0 (mm; block = 50 mm, top face at z = 25 mm):
# cup x +-15, z 25..35; body x +-10, z 35..75; flange x +-45, z 75..95. In block units the
# flange spans x +-0.9 and z 1.5..1.9 above the block's centroid.
TOP_TOOL = {
    "cup": [[-15, 25], [15, 25], [15, 35], [-15, 35]],
    "body": [[-10, 35], [10, 35], [10, 75], [-10, 75]],
    "flange": [[-45, 75], [45, 75], [45, 95], [-45, 95]],
}


def _top_gripper_safety(**kw):
    return Safety(gripper=Gripper(50.0, {"square": TOP_TOOL, "trapezoid": TOP_TOOL}), via_z=13.0, **kw)


def _column(x, height):
    return [Block(SQ, Pose(x, 0.5 + k)) for k in range(height)]


def test_a_slot_between_two_tall_columns_narrower_than_the_flange_is_unreachable():
    # Columns 4 tall at x = +-1.2: a gap of 1.4 (faces at +-0.7). The block (1 wide) fits, the
    # flange (1.8 wide, at z 2.0..2.4 when the block is down) does not: it cuts 0.9 - 0.7 = 0.2 into each.
    placed = _column(-1.2, 4) + _column(1.2, 4)
    target = Block(SQ, Pose(0.0, 0.5))
    s = _top_gripper_safety()
    assert not s.reachable([target], placed)[0]
    hit = r"\+0°: block \d \(square at \(-?1.200, 2.500\)\) hit by the gripper flange .* by 0.200"
    with pytest.raises(SafetyError, match=hit):
        s.plan_approach(SQ, target.pose, placed)
    # the held block alone would pass (0.2 clear on each side)
    assert Safety(via_z=13.0).reachable([target], placed)[0]


def test_the_same_slot_between_columns_wider_than_the_flange_is_reachable_straight_down():
    placed = _column(-1.5, 4) + _column(1.5, 4)  # faces at +-1.0: 0.1 clear of the flange
    s = _top_gripper_safety()
    assert s.reachable([Block(SQ, Pose(0.0, 0.5))], placed)[0]
    assert s.plan_approach(SQ, Pose(0.0, 0.5), placed) == pytest.approx((0.0, 1.0))


@pytest.mark.parametrize(("height", "reachable"), [(1, True), (2, True), (3, False)])
def test_a_block_beside_a_taller_neighbour_is_unreachable_once_the_neighbour_reaches_the_flange(height, reachable):
    # Target square on the floor at x = 0, touching a neighbour column at x = 1 (its face at x = 0.5).
    # The flange, 0.9 to each side, sits 2.0..2.4 high when the block is down: a neighbour 2 tall
    # (top at 2.0) just touches it, 3 tall cuts 0.4 into it. Body and cup (0.2 and 0.3 wide) clear any height.
    s = _top_gripper_safety()
    assert s.reachable([Block(SQ, Pose(0.0, 0.5))], _column(1.0, height))[0] == reachable


def test_the_descent_from_the_via_point_is_swept_against_obstacles():
    # An obstacle x -0.5..0.5, z 5.5..6.5 hangs over the target (0, 0.5). Every approach with
    # height 1 leaves the via descent inside its column: straight down by 1.0, +-30 deg by
    # 0.5, +-60 deg by 1 - sin 60 = 0.134 (> clearance_tol).
    obstacle = np.array([[[-0.5, 5.5], [0.5, 5.5], [0.5, 6.5], [-0.5, 6.5]]])
    s = Safety(via_z=13.0)
    hit = r"-60°: obstacle 0 hit by the held block on the descent from the via point by 0.134"
    with pytest.raises(SafetyError, match=hit):
        s.plan_approach(SQ, Pose(0.0, 0.5), [], obstacle)
    assert Safety().plan_approach(SQ, Pose(0.0, 0.5), [], obstacle) == pytest.approx((0.0, 1.0))  # no via point
    # approach height 1.5: at -60 deg the descent is 1.5 sin 60 = 1.299 to the side, clear of the obstacle
    far = Safety(via_z=13.0, approach_height=1.5).plan_approach(SQ, Pose(0.0, 0.5), [], obstacle)
    assert far == pytest.approx((-1.5 * math.sin(math.radians(60)), 0.75))


def test_reachable_agrees_with_plan_approach_block_by_block():
    s = _top_gripper_safety()
    placed = _column(-1.2, 4) + _column(1.2, 2)
    candidates = [Block(SQ, Pose(x, 0.5)) for x in np.arange(-4.5, 4.6, 0.5)] + [Block(SQ, Pose(4.9, 0.5))]
    mask = s.reachable(candidates, placed)
    for block, ok in zip(candidates, mask, strict=True):
        try:
            s.check_pose(block.shape, block.pose)
            s.plan_approach(block.shape, block.pose, placed)
            expected = True
        except SafetyError:
            expected = False
        assert ok == expected, block
    assert not mask[-1] and mask.any() and not mask.all()


def test_every_known_solution_passes_the_configured_path_checks():
    cfg = OmegaConf.load(ROOT / "conf/env/robot.yaml").backend.safety
    s = Safety(via_z=cfg.via_z, gripper=instantiate(cfg.gripper, _convert_="all"), clearance_tol=cfg.clearance_tol)
    for name, blocks in load_known_solutions().items():
        for k, b in enumerate(blocks):
            s.check_command(b, k, blocks[:k], list(range(k)), task_by_name(name[:3]).obstacle_polygons)


def test_a_tool_over_the_block_cannot_place_an_inverted_trapezoid_but_a_back_face_cup_can():
    # Turned by 180 degrees the tool's parts lie under the block: the cup (z -0.5..-0.7 below the
    # centroid) cuts into the square it is put on.
    support = [Block(SQ, Pose(0.0, 0.5))]
    # the centroid lies 5/9 of the height from the short base (4/9 from the long one)
    inverted = Block("trapezoid", Pose(0.0, 1.0 + 5.0 / 9.0 * TRAPEZOID_HEIGHT, 180.0))
    assert inverted.polygon[:, 1].min() == pytest.approx(1.0)  # the short base lies flush on the square
    assert not _top_gripper_safety().reachable([inverted], support)[0]
    cfg = OmegaConf.load(ROOT / "conf/env/robot.yaml").backend.safety
    shipped = Safety(via_z=cfg.via_z, gripper=instantiate(cfg.gripper, _convert_="all"))
    assert shipped.reachable([inverted], support)[0]
