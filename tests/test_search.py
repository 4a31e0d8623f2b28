"""The beam planner: mirror symmetry, the engine check, the one-block allowance, hard benchmark tasks."""

import json
from pathlib import Path

import numpy as np
import pytest

from bbrl.assembly import Assembly
from bbrl.certify import stands
from bbrl.config import physics_preset
from bbrl.geometry import Block, Pose
from bbrl.placements import ActionSet
from bbrl.search import (
    ClosedLoopSnap,
    EngineCheck,
    PlanError,
    SearchResult,
    _most_robust,
    beam_search,
    best_plan,
    main,
    mirror_symmetric,
    reach_points,
    read_plan,
    verify_plan,
)
from bbrl.tasks import Obstacle, Task, task_by_name
from bbrl.world import DEFAULT_SETTINGS

ROBUST = physics_preset("robust")
#: t11's plan before the hand-built lever (the beam's, width 64-192): a thin chain of inverted trapezoids, margin 0.032.
T11_CHAIN = (
    Block("square", Pose(-2.5, 0.5, 0.0)),
    Block("square", Pose(0.5, 0.5, 0.0)),
    Block("trapezoid", Pose(0.5, 1.4811252243246882, 180.0)),
    Block("trapezoid", Pose(1.0, 2.347150628109127, 180.0)),
    Block("square", Pose(1.5, 3.2320508075688776, 0.0)),
)
HAND_BUILT = Path(__file__).resolve().parents[1] / "outputs/reference/certification/hand_built/t11_hook.json"


def test_mirror_symmetry_needs_mirrored_targets_obstacles_and_actions():
    sym = Task("sym", targets=((-2.0, 3.0), (2.0, 3.0)), obstacles=(Obstacle(0.0, 0.5, 1.0),))
    assert mirror_symmetric(sym, ActionSet())
    assert not mirror_symmetric(Task("one side", targets=((-2.0, 3.0),)), ActionSet())
    lopsided = Task("obstacle off centre", targets=((0.0, 3.0),), obstacles=(Obstacle(0.5, 0.5, 1.0),))
    assert not mirror_symmetric(lopsided, ActionSet())
    assert not mirror_symmetric(sym, ActionSet(offsets=(0.0, 0.5)))


def test_the_engine_check_agrees_with_a_fresh_replay_and_caches_prefixes():
    square = [Block("square", Pose(0.0, 0.5 + k, 0.0)) for k in range(3)]
    leaning = [Block("square", Pose(0.0, 0.5, 0.0)), Block("square", Pose(0.5, 1.5, 0.0))]  # centroid on the edge
    check = EngineCheck(DEFAULT_SETTINGS)
    assert check.stands(tuple(square)) == stands(square, DEFAULT_SETTINGS)[0] is True
    assert check.stands(tuple(leaning)) == stands(leaning, DEFAULT_SETTINGS)[0] is False
    n = check.placements
    assert check.stands(tuple(square[:2])) and check.placements == n  # a cached prefix costs no settle


def _result(n, margin, fewest, stands=True):
    blocks = tuple(Block("square", Pose(0.0, 0.5 + k, 0.0)) for k in range(n))
    return SearchResult("t", True, blocks, margin, 0, 0.0, 1, stands, fewest)


def test_one_block_more_than_the_fewest_any_search_found_and_never_two():
    # a search that found 5 blocks first but returned 6 (for margin), another that returned 7
    best = _most_robust([_result(6, 0.30, 5), _result(7, 0.50, 7), _result(5, 0.20, 5)])
    assert len(best.blocks) == 6
    # a standing plan beats a shorter one that falls in the engine
    assert len(_most_robust([_result(4, 0.5, 4, stands=False), _result(6, 0.1, 6)]).blocks) == 6


@pytest.mark.parametrize("name", ["t07_twin_towers", "t12_high_arch"])  # t13: the test below
def test_beam_planner_solves_hard_tasks_with_plans_that_stand_in_the_engine_at_every_step(name):
    task = task_by_name(name)
    r = best_plan(task, ROBUST, width=128)
    assert r.solved and r.stands and Assembly(task, r.blocks).solved()
    a = Assembly(task)
    for b in r.blocks:  # every step is a feasible placement under the planner's physics
        fs = a.feasible(ROBUST).candidates
        assert np.min(np.abs(fs.polygon - b.polygon).reshape(len(fs), -1).max(1)) < 1e-9
        a = a.add(b)
    # independent truth: a fresh engine world, block by block
    assert stands(r.blocks, DEFAULT_SETTINGS) == (True, -1)


def test_without_the_engine_check_a_t13_plan_that_falls_can_win_under_friction_on_slanted_faces():
    # with friction on every face but the vertical ones (side_normal_z 0.05, the rule before the physics gap was
    # measured), RBE calls a keystone held only by friction on two parallel 60-degree faces stable; the engine lets
    # it slide down, and the engine check rejects it
    from dataclasses import replace

    task = task_by_name("t13_keystone")
    slanted = replace(ROBUST, contact=ROBUST.contact.replace(side_normal_z=0.05))
    plain = beam_search(task, slanted, width=128)
    checked = beam_search(task, slanted, width=128, engine=EngineCheck(DEFAULT_SETTINGS))
    assert plain.stands is None and checked.stands is True
    assert not stands(plain.blocks, DEFAULT_SETTINGS)[0] and stands(checked.blocks, DEFAULT_SETTINGS)[0]


def test_with_friction_only_on_flat_faces_the_plain_t13_plan_stands_in_the_engine():
    # the default (side_normal_z 0.55): the keystone must be a wedge that normal forces alone hold, and the plan that
    # RBE alone picks stands in an independent engine
    task = task_by_name("t13_keystone")
    plain = beam_search(task, ROBUST, width=128)
    assert plain.solved and plain.stands is None
    assert stands(plain.blocks, DEFAULT_SETTINGS) == (True, -1)


def test_a_deep_reach_covers_the_points_around_the_target_and_a_shallow_one_may_not():
    import shapely

    task = Task("top face", targets=((0.0, 2.0),))  # exactly on the top face of a two-square column
    shallow = beam_search(task, ROBUST, width=16)
    deep = beam_search(task, ROBUST, width=16, reach_margin=0.1)
    assert shallow.solved and deep.solved
    assert reach_points(task.target_array, 0.0).shape == (1, 1, 2)
    assert reach_points(task.target_array, 0.1).shape == (1, 9, 2)

    def covered(r):  # independent truth: the disc of radius r around the target inside the union of blocks
        union = shapely.union_all([shapely.Polygon(b.polygon) for b in deep.blocks])
        return union.buffer(1e-6).covers(shapely.Point(task.targets[0]).buffer(r, 8))

    assert covered(0.09)
    assert len(deep.blocks) >= len(shallow.blocks)


def test_noisy_engine_check_fails_a_plan_that_stands_exactly_but_falls_under_noise():
    from bbrl.certify import PAPER_NOISE
    from bbrl.tasks import load_known_solutions

    del load_known_solutions
    plan = T11_CHAIN  # stands exactly; about two thirds of noisy draws stand
    exact = EngineCheck(DEFAULT_SETTINGS)
    strict = EngineCheck(DEFAULT_SETTINGS, noise=PAPER_NOISE, draws=20, min_fraction=0.95)
    lenient = EngineCheck(DEFAULT_SETTINGS, noise=PAPER_NOISE, draws=20, min_fraction=0.2)
    assert exact.stands(plan) and strict.stands_exactly(plan)
    assert not strict.stands(plan) and lenient.stands(plan)


def test_closed_loop_snap_commands_the_planned_block_on_the_drifted_structure_or_nowhere():
    task = Task("column", targets=((0.0, 1.8),))
    drifted = (Block("square", Pose(0.08, 0.5, 0.0)),)  # the first block landed 0.08 to the right
    snap = ClosedLoopSnap(task, ROBUST, tolerance=0.25)
    on_top = snap(drifted, Block("square", Pose(0.0, 1.5, 0.0)))
    assert on_top is not None and np.allclose([on_top.pose.x, on_top.pose.z], [0.08, 1.5])
    assert snap(drifted, Block("square", Pose(3.0, 5.5, 0.0))) is None  # nothing feasible near it
    assert ClosedLoopSnap(task, ROBUST, tolerance=0.05)(drifted, Block("square", Pose(0.0, 1.5, 0.0))) is None


def test_closed_loop_noisy_check_fails_a_draw_that_the_loop_could_not_follow():
    from bbrl.backend import PlacementNoise

    plan = tuple(Block("square", Pose(0.0, 0.5 + k, 0.0)) for k in range(2))
    noise = PlacementNoise(xz=0.01)

    class Nowhere:
        def __call__(self, settled, planned):
            return None if settled else planned  # the first block is placed, the second finds no candidate

    assert EngineCheck(DEFAULT_SETTINGS, noise=noise, draws=4, min_fraction=1.0).stands(plan)
    assert not EngineCheck(DEFAULT_SETTINGS, noise=noise, draws=4, min_fraction=0.25, snap=Nowhere()).stands(plan)
    snap = ClosedLoopSnap(Task("column", targets=((0.0, 1.8),)), ROBUST)
    assert EngineCheck(DEFAULT_SETTINGS, noise=noise, draws=4, min_fraction=1.0, snap=snap).stands(plan)


def test_a_hand_built_plan_is_verified_like_a_search_result_and_gets_the_action_sets_exact_poses():
    name, blocks = read_plan(HAND_BUILT)
    task = task_by_name(name)
    r = verify_plan(task, blocks, ROBUST)
    assert name == "t11_hook" and r.solved and r.stands and len(r.blocks) == 7
    # written to four decimals; stored as the candidates' poses (the trapezoid on two squares: 2 + sqrt(3)/2 * 5/9)
    assert r.blocks[4].pose.z == pytest.approx(2.0 + np.sqrt(3) / 2 * 5 / 9, abs=1e-12) and blocks[4].pose.z == 2.4811
    assert Assembly(task, r.blocks).solved() and stands(r.blocks, DEFAULT_SETTINGS)[0]
    assert r.margin == pytest.approx(1 / 6, abs=1e-3)  # as t12's plan, the same lever mirrored


def test_a_hand_built_plan_off_the_action_set_or_short_of_the_targets_is_refused(tmp_path):
    task = task_by_name("t11_hook")
    _, blocks = read_plan(HAND_BUILT)
    off = [*blocks[:4], Block("trapezoid", Pose(3.6, 2.4811, 180.0)), *blocks[5:]]  # 0.1 off its face's offsets
    with pytest.raises(PlanError, match="block 4 .* not a feasible placement"):
        verify_plan(task, off, ROBUST)
    with pytest.raises(PlanError, match="do not reach every target"):
        verify_plan(task, blocks[:-1], ROBUST)
    bad = tmp_path / "plan.json"
    bad.write_text(json.dumps({"task": "t11_hook", "placements": [{"shape": "square", "x": 0.0}]}))
    with pytest.raises(PlanError, match=r"placements\[0\]"):
        read_plan(bad)
    bad.write_text(json.dumps({"task": "no_such_task", "placements": [blocks[0].as_dict()]}))
    with pytest.raises(SystemExit, match="not a benchmark task"):
        main(["--plan", str(bad)])


def test_the_hand_built_t11_lever_is_robust_where_the_searched_chain_is_not():
    from bbrl.certify import PAPER_NOISE

    _, lever = read_plan(HAND_BUILT)
    lever = verify_plan(task_by_name("t11_hook"), lever, ROBUST).blocks
    check = EngineCheck(DEFAULT_SETTINGS, noise=PAPER_NOISE, draws=10, min_fraction=0.8)
    assert check.stands(lever) and not check.stands(T11_CHAIN)


def test_a_search_with_write_keeps_a_hand_built_solution_unless_told_to_replace_it(tmp_path, monkeypatch, capsys):
    import functools

    import bbrl.search as search_mod
    import bbrl.tasks as tasks_mod

    path = tmp_path / "known_solutions.json"
    data = json.loads(tasks_mod.KNOWN_SOLUTIONS.read_text(encoding="utf-8"))
    entry = data["solutions"]["t01_column"]
    data["solutions"]["t01_column"] = {**entry, "n_blocks": 9, "hand_built": "by hand"}  # any search beats 9 blocks
    data["generated_by"] = "python -m bbrl.search --write"
    path.write_text(json.dumps(data))
    monkeypatch.setattr(search_mod, "KNOWN_SOLUTIONS", path)
    monkeypatch.setattr(
        search_mod, "store_known_solutions", functools.partial(tasks_mod.store_known_solutions, path=path)
    )
    monkeypatch.setattr(search_mod, "load_known_solutions", functools.partial(tasks_mod.load_known_solutions, path))

    main(["--tasks", "t01", "--width", "4", "--write"])
    kept = json.loads(path.read_text())
    assert (
        kept["solutions"]["t01_column"]["n_blocks"] == 9 and "kept the hand-built solution" in capsys.readouterr().out
    )
    assert kept["generated_by"].endswith("; hand-built: t01_column, t11_hook")
    main(["--tasks", "t01", "--width", "4", "--write", "--replace"])
    replaced = json.loads(path.read_text())
    assert (
        "hand_built" not in replaced["solutions"]["t01_column"] and replaced["solutions"]["t01_column"]["n_blocks"] < 9
    )
    assert replaced["generated_by"].endswith("; hand-built: t11_hook")  # the other hand-built entry is still there
