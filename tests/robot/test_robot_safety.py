import math

import pytest

from bbrl.geometry import Block, Pose
from bbrl.stability import ContactModel
from bbrl.tasks import load_known_solutions
from robot.safety import Safety, SafetyError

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
