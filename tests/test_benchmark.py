"""The 15 benchmark tasks: every known solution replays, and the paper's claims about the tasks hold."""

import numpy as np
import pytest

from bbrl import geometry as geo
from bbrl.assembly import Assembly
from bbrl.certify import stands
from bbrl.config import physics_preset
from bbrl.stability import feasibility, interface_columns
from bbrl.tasks import benchmark, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS

TASKS = {t.name: t for t in benchmark()}
SOLUTIONS = load_known_solutions()
ROBUST = physics_preset("robust")  # the default physics the certificates were made with
#: Certificates that the engine does not confirm yet (bbrl.certify plans; README "Certified benchmark"):
#: strict xfail, so a fixed certificate makes the test fail until it is taken off this list.
ENGINE_FAILS: dict[str, str] = {}
UNSOLVED = {n: "no plan under the robust default within the block budget (beam width 192)"
            for n, b in SOLUTIONS.items() if not b}  # fmt: skip


def test_every_task_has_a_known_solution():
    assert sorted(SOLUTIONS) == sorted(TASKS)


def _marked(table):
    return [pytest.param(n, marks=pytest.mark.xfail(reason=table[n], strict=True)) if n in table else n
            for n in sorted(TASKS)]  # fmt: skip


@pytest.mark.parametrize("name", _marked(UNSOLVED))
def test_known_solution_replays_as_feasible_stable_placements_that_reach_all_targets(name):
    task, blocks = TASKS[name], SOLUTIONS[name]
    assert 0 < len(blocks) <= task.max_blocks
    a = Assembly(task)
    for step, block in enumerate(blocks):
        assert not a.solved(), f"{name}: solved before step {step}, the episode would have ended"
        fs = a.feasible(ROBUST)
        keys = {
            geo.canonical_key(geo.SHAPE_NAMES[s], p, 4)
            for s, p in zip(fs.candidates.shape, fs.candidates.polygon, strict=True)
        }
        assert geo.canonical_key(block.shape, block.polygon, 4) in keys, (
            f"{name}: step {step} is not a feasible placement"
        )
        a = a.add(block)
        assert a.is_valid(ROBUST) and a.stability(ROBUST, margin=False).stable
    assert a.solved()


@pytest.mark.parametrize("name", _marked({**ENGINE_FAILS, **UNSOLVED}))
def test_known_solution_stands_in_the_rigid_body_engine_at_every_step(name):
    assert SOLUTIONS[name], f"{name}: no stored solution"
    ok, fell_at = stands(SOLUTIONS[name], DEFAULT_SETTINGS)
    assert ok, f"{name}: the engine dropped a block at step {fell_at + 1} of the certificate"


def test_t06_reaches_its_overhanging_target_with_a_counterweight():
    # the lever: every block off the floor; its load lies over (or past) the edge of the floor footprint
    # on the target's side without the counterweight, inside it with; the counterweight comes first, and
    # without it the structure falls (robust physics and the engine)
    task, blocks = TASKS["t06_counterweight"], SOLUTIONS["t06_counterweight"]
    polys = Assembly(task, tuple(blocks)).polygons
    ifs = geo.interfaces(polys)
    on_floor = {int(b) for a, b in zip(ifs.a, ifs.b, strict=True) if a < 0}
    edge = max(max(ifs.p0[i][0], ifs.p1[i][0]) for i in range(len(ifs.a)) if ifs.a[i] < 0)
    assert task.targets[0][0] >= edge + 1.0  # the target overhangs the footprint by a block
    reaching = min(i for i in range(len(polys)) if geo.contains_points(polys[i : i + 1], task.target_array).any())
    carried = [i for i in range(len(polys)) if i not in on_floor]

    def load_x(ids):
        areas = np.array([geo.polygon_area(polys[i]) for i in ids])
        return float(areas @ np.array([geo.polygon_centroid(polys[i])[0] for i in ids]) / areas.sum())

    assert load_x(carried) < edge - 0.1
    counterweights = [
        i for i in carried
        if i < reaching
        and load_x([j for j in carried if j != i]) >= edge - 1e-9
        and not Assembly(task, tuple(b for j, b in enumerate(blocks) if j != i)).stability(ROBUST, margin=False).stable
        and not stands([b for j, b in enumerate(blocks) if j != i], DEFAULT_SETTINGS)[0]  # the engine drops it too
    ]  # fmt: skip
    assert counterweights


def test_t07_is_long_horizon():
    assert len(SOLUTIONS["t07_twin_towers"]) >= 8


def test_t13_has_a_block_carried_in_compression_by_two_others():
    task, blocks = TASKS["t13_keystone"], SOLUTIONS["t13_keystone"]
    polys = Assembly(task, tuple(blocks)).polygons
    ifs = geo.interfaces(polys)
    cents = np.array([geo.polygon_centroid(p) for p in polys])
    found = False
    for k in range(len(polys)):
        mine = (ifs.a == k) | (ifs.b == k)
        others = {int(o) for o in np.where(ifs.a[mine] == k, ifs.b[mine], ifs.a[mine])}
        if -1 in others or len(others) != 2:
            continue
        row_of = np.full(len(polys), -1)
        row_of[k] = 0
        w = np.array([0.0, geo.polygon_area(polys[k]), 0.0])

        def own(sel, k=k, row_of=row_of):
            return interface_columns(
                geo.Interfaces(*(getattr(ifs, f)[sel] for f in ("a", "b", "p0", "p1", "normal"))), cents, row_of, 3, 0.8
            )

        o1, o2 = sorted(others)
        one = mine & ((ifs.a == o1) | (ifs.b == o1))
        two = mine & ((ifs.a == o2) | (ifs.b == o2))
        if (
            feasibility(own(one), w)[0] != "stable"
            and feasibility(own(two), w)[0] != "stable"
            and feasibility(own(mine), w)[0] == "stable"
        ):
            found = True
    assert found


def test_benchmark_figure_renders(tmp_path):
    from bbrl.plots import benchmark_figure

    out = benchmark_figure(list(TASKS.values()), SOLUTIONS, tmp_path / "tasks.png")
    assert out.stat().st_size > 10_000
