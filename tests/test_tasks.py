"""Task files: schema, validation errors that name the file and field, the benchmark's claims; the known solutions."""

import numpy as np
import pytest

from bbrl import tasks
from bbrl.geometry import Block, Pose
from bbrl.tasks import TaskError, load_known_solutions, load_task, merge_solutions, store_known_solutions


def write(tmp_path, text, name="task.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_schema_example_from_the_docs_loads(tmp_path):
    p = write(
        tmp_path,
        "name: t06_counterweight\ntargets: [[3.5, 2.0]]\nobstacles:\n  - {x: 3.5, z: 0.5, size: 1.0}\n"
        "shapes: [square, trapezoid]\nmax_blocks: 10\n",
    )
    t = load_task(p)
    assert t.name == "t06_counterweight"
    assert t.targets == ((3.5, 2.0),)
    assert t.obstacles[0].size == 1.0
    assert t.shapes == ("square", "trapezoid") and t.max_blocks == 10


def test_optional_fields_default_to_both_shapes_and_ten_blocks(tmp_path):
    t = load_task(write(tmp_path, "name: a\ntargets: [[0, 1]]\n"))
    assert t.shapes == ("square", "trapezoid") and t.max_blocks == 10 and t.obstacles == ()


@pytest.mark.parametrize(
    ("text", "field", "what"),
    [
        ("name: a\ntargets: [[0, 1]]\ncolour: red\n", "unknown key", "colour"),
        ("name: a\n", "'targets'", "missing"),
        ("name: a\ntargets: []\n", "'targets'", "non-empty"),
        ("name: a\ntargets: [[7, 1]]\n", "'targets[0]'", "outside the construction space"),
        ("name: a\ntargets: [[0, -1]]\n", "'targets[0]'", "outside"),
        ("name: a\ntargets: [[0, 1, 2]]\n", "'targets[0]'", "expected a point"),
        ("name: a\ntargets: [['x', 1]]\n", "'targets[0][0]'", "expected a number"),
        ("name: a\ntargets: [[0, 1]]\nobstacles:\n  - {x: 0, z: 1, size: 1}\n", "'targets[0]'", "inside obstacles[0]"),
        ("name: a\ntargets: [[0, 3]]\nobstacles:\n  - {x: 0, z: 1, size: 0}\n", "'obstacles[0].size'", "positive"),
        ("name: a\ntargets: [[0, 3]]\nobstacles:\n  - {x: 0, z: 1, size: -1}\n", "'obstacles[0].size'", "positive"),
        ("name: a\ntargets: [[0, 3]]\nobstacles:\n  - {x: 4.8, z: 1, size: 1}\n", "'obstacles[0]'", "leaves the space"),
        ("name: a\ntargets: [[0, 3]]\nobstacles:\n  - {x: 0, z: 1}\n", "'obstacles[0]'", "missing ['size']"),
        ("name: a\ntargets: [[0, 3]]\nobstacles:\n  - {x: 0, z: 1, size: one}\n", "'obstacles[0].size'", "number"),
        ("name: a\ntargets: [[0, 3]]\nshapes: [hexagon]\n", "'shapes[0]'", "unknown shape"),
        ("name: a\ntargets: [[0, 3]]\nmax_blocks: 0\n", "'max_blocks'", "positive integer"),
        ("name: a\ntargets: [[0, 3]]\nmax_blocks: 2.5\n", "'max_blocks'", "positive integer"),
        ("targets: [[0, 3]]\n", "'name'", "non-empty string"),
        ("- just a list\n", "expected a mapping", ""),
        ("name: [unclosed\n", "invalid YAML", ""),
    ],
)
def test_bad_task_files_name_the_file_and_the_field(tmp_path, text, field, what):
    p = write(tmp_path, text, "bad_task.yaml")
    with pytest.raises(TaskError) as err:
        load_task(p)
    msg = str(err.value)
    assert str(p) in msg and field in msg and what in msg


def test_missing_file_is_a_task_error(tmp_path):
    with pytest.raises(TaskError, match="cannot read"):
        load_task(tmp_path / "nope.yaml")


def test_duplicate_names_are_rejected(tmp_path):
    a = write(tmp_path, "name: same\ntargets: [[0, 1]]\n", "a.yaml")
    b = write(tmp_path, "name: same\ntargets: [[0, 2]]\n", "b.yaml")
    with pytest.raises(TaskError, match="also the name of"):
        tasks.load_tasks([a, b])


def test_benchmark_has_fifteen_tasks_in_order():
    b = tasks.benchmark()
    assert [t.name.split("_")[0] for t in b] == [f"t{i:02d}" for i in range(1, 16)]


def _column_blocked(task, target):
    """Whether a vertical segment from the floor to the target passes through an obstacle."""
    tx, tz = target
    return any(abs(tx - o.x) < o.size / 2 and o.z - o.size / 2 < tz for o in task.obstacles)


@pytest.mark.parametrize("number", [4, 8, 9, 12, 13, 14, 15])
def test_spanning_tasks_have_every_target_above_an_obstacle(number):
    task = tasks.benchmark()[number - 1]
    assert all(_column_blocked(task, t) for t in task.targets)


def test_at_least_two_tasks_have_several_targets():
    assert sum(len(t.targets) > 1 for t in tasks.benchmark()) >= 2


def test_obstacle_polygons_are_axis_aligned_squares():
    t = tasks.benchmark()[3]
    polys = t.obstacle_polygons
    assert polys.shape == (3, 4, 2)
    assert np.allclose(polys[0], [[-1.3, 0.0], [-0.5, 0.0], [-0.5, 0.8], [-1.3, 0.8]])


def _entry(solved: bool, n_blocks: int, margin: float) -> dict:
    return {"solved": solved, "n_blocks": n_blocks, "margin": margin, "placements": [{"n": n_blocks}]}


STORED = {"t07": _entry(True, 9, 0.0), "t01": _entry(True, 2, 0.247)}


def test_a_failed_search_keeps_the_stored_solution():
    merged, kept = merge_solutions(STORED, {"t07": _entry(False, 0, 0.0)})
    assert merged["t07"] == STORED["t07"] and kept == ["t07"]


def test_a_longer_plan_keeps_the_stored_solution_and_a_shorter_one_replaces_it():
    merged, kept = merge_solutions(STORED, {"t07": _entry(True, 10, 0.5)})
    assert merged["t07"]["n_blocks"] == 9 and kept == ["t07"]
    merged, kept = merge_solutions(STORED, {"t07": _entry(True, 8, 0.0)})
    assert merged["t07"]["n_blocks"] == 8 and kept == []


def test_equal_length_plans_are_ranked_by_margin():
    assert merge_solutions(STORED, {"t01": _entry(True, 2, 0.3)})[0]["t01"]["margin"] == 0.3
    assert merge_solutions(STORED, {"t01": _entry(True, 2, 0.1)})[0]["t01"]["margin"] == 0.247


def test_new_tasks_are_added_and_the_result_is_sorted_by_task():
    merged, kept = merge_solutions(STORED, {"t03": _entry(False, 0, 0.0)})
    assert list(merged) == ["t01", "t03", "t07"] and kept == []


def _plan(*blocks: Block, margin: float = 0.1) -> dict:
    return {"solved": True, "n_blocks": len(blocks), "margin": margin, "placements": [b.as_dict() for b in blocks]}


def test_stored_solutions_load_back_as_the_blocks_written_and_a_worse_plan_is_kept_out(tmp_path):
    path = tmp_path / "known_solutions.json"
    one = Block("square", Pose(0.5, 0.5, 0.0))
    two = (Block("trapezoid", Pose(-1.0, 0.4, 0.0)), Block("square", Pose(-1.0, 1.3, 90.0)))
    assert store_known_solutions({"t02": _plan(*two), "t01": _plan(one)}, "test", "rbe", path=path) == []
    assert load_known_solutions(path) == {"t01": [one], "t02": list(two)}
    kept = store_known_solutions({"t01": _plan(*two)}, "again", "robust", path=path)
    assert kept == ["t01"] and load_known_solutions(path)["t01"] == [one]
    store_known_solutions({"t01": _plan(*two)}, "replace", "robust", replace=True, path=path)
    assert load_known_solutions(path)["t01"] == list(two)


def test_every_benchmark_task_has_a_stored_solution():
    assert sorted(load_known_solutions()) == [t.name for t in tasks.benchmark()]
