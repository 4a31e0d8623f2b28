"""Storing search results: a stored benchmark solution is never replaced by a worse plan."""

from bbrl.search import merge_solutions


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
