"""The finite action set: enumeration, deduplication, validity and feasibility."""

import numpy as np
import pytest
import shapely

from bbrl import geometry as geo
from bbrl import placements, stability
from bbrl.assembly import Assembly, Physics
from bbrl.geometry import Block, Pose
from bbrl.placements import ActionSet, enumerate_candidates, feasible_placements
from bbrl.tasks import Obstacle, Task

SQUARE_ONLY = ("square",)


def sq(x, z):
    return Block("square", Pose(x, z)).polygon


def test_square_floor_placements_lie_on_the_documented_grid():
    c = enumerate_candidates(np.zeros((0, 4, 2)), SQUARE_ONLY)
    xs = sorted(c.pose[:, 0].round(9).tolist())
    assert xs == [x / 2 for x in range(-9, 10)]  # -4.5, -4.0, ..., 4.5
    assert np.allclose(c.pose[:, 1], 0.5)


def test_every_face_of_the_trapezoid_can_rest_on_the_floor():
    c = enumerate_candidates(np.zeros((0, 4, 2)), ("trapezoid",))
    at_zero = c.subset(np.nonzero(np.isclose(c.pose[:, 0] - 0.0, 0.0) | (c.support == -1))[0])
    assert set(at_zero.face.tolist()) == {0, 1, 2, 3}
    for poly in c.polygon:
        assert poly[:, 1].min() == pytest.approx(0.0, abs=1e-12)


def test_squares_on_a_square_use_the_five_offsets_and_only_overlapping_ones_are_feasible():
    base = np.stack([sq(0, 0.5)])
    c = enumerate_candidates(base, SQUARE_ONLY)
    # (+-1, 1.5) is also an offset of the side faces, where it is enumerated first
    on_top = c.pose[np.isclose(c.pose[:, 1], 1.5)]
    assert sorted(on_top[:, 0].round(9).tolist()) == [-1.0, -0.5, 0.0, 0.5, 1.0]
    fs = feasible_placements(base, SQUARE_ONLY, np.zeros((0, 4, 2)))
    top = fs.candidates.pose[np.isclose(fs.candidates.pose[:, 1], 1.5)]
    # |offset| = 1 leaves only a corner contact; |offset| = 0.5 is the marginal limit (stable)
    assert sorted(top[:, 0].round(9).tolist()) == [-0.5, 0.0, 0.5]


def test_enumeration_is_deterministic_and_floor_first():
    base = np.stack([sq(0, 0.5), sq(0.5, 1.5)])
    a = enumerate_candidates(base, geo.SHAPE_NAMES)
    b = enumerate_candidates(base.copy(), geo.SHAPE_NAMES)
    assert np.array_equal(a.pose, b.pose) and np.array_equal(a.support, b.support)
    n_floor = int((a.support == -1).sum())
    assert (a.support[:n_floor] == -1).all() and (a.support[n_floor:] >= 0).all()
    assert (np.diff(a.support[n_floor:]) >= 0).all()


def test_identical_polygons_are_enumerated_once():
    base = np.stack([sq(-0.5, 0.5), sq(0.5, 0.5)])  # a square on top can come from either support
    c = enumerate_candidates(base, geo.SHAPE_NAMES)
    keys = [geo.canonical_key(geo.SHAPE_NAMES[s], p, 5) for s, p in zip(c.shape, c.polygon, strict=True)]
    assert len(keys) == len(set(keys))
    on_top = [p for p in c.polygon if np.allclose(geo.polygon_centroid(p), [0.0, 1.5])]
    assert len(on_top) == 1


def test_a_block_touching_an_obstacle_is_invalid():
    obstacle = np.stack([geo.box_polygon(1.0, 0.5, 1.0)])
    c = enumerate_candidates(np.zeros((0, 4, 2)), SQUARE_ONLY)
    ok = placements.valid_mask(c, np.zeros((0, 4, 2)), obstacle)
    valid_x = set(c.pose[ok, 0].round(9).tolist())
    assert 0.0 not in valid_x and 2.0 not in valid_x  # they touch the obstacle's sides
    assert 1.0 not in valid_x  # overlaps it
    assert -0.5 in valid_x and 2.5 in valid_x


def test_blocks_outside_the_space_or_overlapping_are_invalid():
    polys = np.stack([sq(0, 0.5)])
    assert not placements.is_valid(sq(0.5, 0.5), polys, np.zeros((0, 4, 2)))  # overlaps
    assert placements.is_valid(sq(1.0, 0.5), polys, np.zeros((0, 4, 2)))  # touches: contact
    assert not placements.is_valid(sq(4.9, 0.5), polys, np.zeros((0, 4, 2)))  # outside
    assert not placements.is_valid(sq(0, 10.0), polys, np.zeros((0, 4, 2)))  # above the space


def brute_force_feasible(polys, shapes, obstacles):
    """Independent truth: shapely for validity, the full stability check for every candidate."""
    cands = enumerate_candidates(polys, shapes)
    out = []
    space = shapely.box(geo.X_MIN, geo.Z_MIN, geo.X_MAX, geo.Z_MAX)
    placed = [shapely.Polygon(p) for p in polys]
    obs = [shapely.Polygon(o) for o in obstacles]
    for i, poly in enumerate(cands.polygon):
        sp = shapely.Polygon(poly)
        if not space.buffer(1e-9).contains(sp):
            continue
        if any(sp.intersection(q).area > 1e-9 for q in placed):
            continue
        if any(sp.distance(o) <= 1e-6 for o in obs):
            continue
        if stability.check([*polys, poly], margin=False).stable:
            out.append(i)
    return cands.subset(np.array(out, dtype=int))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_feasible_set_equals_brute_force_on_random_assemblies(seed):
    rng = np.random.default_rng(seed)
    task = Task("random", ((0.0, 9.0),), (Obstacle(2.5, 0.5, 1.0),))
    a = Assembly(task)
    for _ in range(6):
        fs = a.feasible()
        truth = brute_force_feasible(a.polygons, task.shapes, task.obstacle_polygons)
        assert np.allclose(fs.candidates.pose, truth.pose)
        if len(fs) == 0:
            break
        a = a.add(fs.candidates.placement(int(rng.integers(len(fs)))).block)


def test_solver_failures_are_counted_and_infeasible(monkeypatch):
    from bbrl.stability import context

    base = np.stack([sq(0, 0.5)])
    truth = feasible_placements(base, SQUARE_ONLY, np.zeros((0, 4, 2)))
    monkeypatch.setattr(context, "feasible_point", lambda A, w: ("solver_failure", float("inf"), None))
    fs = feasible_placements(base, SQUARE_ONLY, np.zeros((0, 4, 2)))
    # a block on the base needs the full solve, which fails: counted and infeasible; blocks standing on
    # the floor alone are decided by certificates without a solve
    on_base = np.isclose(truth.candidates.pose[:, 1], 1.5)
    assert on_base.sum() == 3 and fs.n_solver_failures == 3
    assert np.array_equal(fs.candidates.pose, truth.candidates.pose[~on_base])


def test_action_set_rejects_an_empty_offset_list():
    with pytest.raises(ValueError, match="offsets"):
        ActionSet(offsets=())


def rollout_states(seed, n_states, max_blocks=10, contact=stability.ContactModel()):
    """States of seeded random feasible rollouts on benchmark tasks (with obstacles), empty state included."""
    from bbrl.tasks import benchmark

    rng = np.random.default_rng(seed)
    tasks = benchmark()
    physics = Physics(contact=contact)
    out = []
    while len(out) < n_states:
        a = Assembly(tasks[int(rng.integers(len(tasks)))])
        for _ in range(int(rng.integers(1, max_blocks + 1))):
            fs = a.feasible(physics)
            if len(fs) == 0:
                break
            a = a.add(fs.candidates.placement(int(rng.integers(len(fs)))).block)
        out.append(a)
    return out


ROBUST = stability.ContactModel(tol=1e-3, angle_tol_deg=1.0, min_margin=0.05)


@pytest.mark.parametrize("certificates", [True, False], ids=["certificates", "nnls_only"])
@pytest.mark.parametrize(
    "contact",
    [stability.ContactModel(), ROBUST, stability.ContactModel(inset=0.05)],
    ids=["rbe", "min_margin", "inset"],
)
def test_feasible_set_equals_checking_every_valid_candidate_with_the_public_check(contact, certificates, monkeypatch):
    # The feasible set's shortcuts (certificates for the candidate's own equilibrium and for standing on
    # the floor alone, components, the batched full systems) against the brute-force definition:
    # the same candidates, in the same order, as stability.check of assembly + candidate for each one.
    # Without certificates (all "unknown") every candidate takes the one-by-one NNLS path.
    from bbrl.stability import cone

    if not certificates:
        monkeypatch.setattr(cone, "decide", lambda cols, loads: np.full(len(cols), cone.UNKNOWN, np.int8))
    for state in rollout_states(seed=11, n_states=8 if certificates else 4, contact=contact):
        polys = state.polygons
        fs = state.feasible(Physics(contact=contact))
        c = enumerate_candidates(polys, state.task.shapes)
        valid = c.subset(np.nonzero(placements.valid_mask(c, polys, state.task.obstacle_polygons, contact.tol))[0])
        keep = [i for i, p in enumerate(valid.polygon) if stability.check([*polys, p], contact, margin=False).stable]
        truth = valid.subset(np.array(keep, dtype=int))
        assert fs.n_valid == len(valid)
        for field in ("shape", "pose", "support", "support_face", "face", "offset"):
            assert np.array_equal(getattr(fs.candidates, field), getattr(truth, field)), field


def test_valid_mask_equals_the_full_separating_axis_test_on_noisy_states():
    # valid_mask decides far pairs by their bounding boxes; the full table of geometry.separation is the truth.
    rng = np.random.default_rng(3)
    obstacles = np.stack([geo.box_polygon(2.5, 0.5, 1.0), geo.box_polygon(-3.0, 4.0, 1.0)])
    for state in rollout_states(seed=5, n_states=10):
        polys = state.polygons
        if len(polys):  # small rotations and shifts, as observed blocks have
            th = np.radians(rng.normal(0, 0.5, len(polys)))
            rot = np.stack([np.stack([np.cos(th), -np.sin(th)], -1), np.stack([np.sin(th), np.cos(th)], -1)], -2)
            centre = polys.mean(1, keepdims=True)
            polys = np.einsum("nij,nvj->nvi", rot, polys - centre) + centre + rng.normal(0, 0.002, (len(polys), 1, 2))
        c = enumerate_candidates(polys, geo.SHAPE_NAMES)
        for pen, clear in ((1e-6, 1e-6), (1e-3, 1e-3), (0.06, 0.03), (0.03, 0.06)):
            truth = geo.inside_space(c.polygon, clear)
            truth &= (geo.separation(c.polygon, obstacles) > clear).all(1)
            if len(polys):
                truth &= (geo.separation(c.polygon, polys) >= -pen).all(1)
            assert np.array_equal(placements.valid_mask(c, polys, obstacles, pen, clear), truth)


def test_penetration_and_clearance_are_separate_tolerances():
    # Hand-placed squares (side 1): a neighbour 0.04 into the placed block, an obstacle 0.04 away,
    # a block 0.04 past the space's right wall. Each answers only to its own tolerance.
    placed = np.stack([sq(0.0, 0.5)])
    none = np.zeros((0, 4, 2))
    into = sq(0.96, 0.5)  # overlaps the placed square by 0.04
    assert not placements.is_valid(into, placed, none, 0.03, 0.10)
    assert placements.is_valid(into, placed, none, 0.06, 0.0)
    obstacle = np.stack(
        [geo.box_polygon(2.54, 0.5, 1.0)]
    )  # its left face at x = 2.04: 0.04 from the right face of sq(1.5)
    near = sq(1.5, 0.5)
    assert placements.is_valid(near, none, obstacle, 0.10, 0.03)
    assert not placements.is_valid(near, none, obstacle, 0.0, 0.06)
    past = sq(geo.X_MAX - 0.46, 0.5)  # its right face 0.04 past X_MAX
    assert placements.is_valid(past, none, none, 0.0, 0.06)
    assert not placements.is_valid(past, none, none, 0.10, 0.03)
    # The contact model carries them to the feasible set: the decoupled robot values, and the single
    # tol they default to (None follows tol, also through replace).
    robot = stability.ContactModel(tol=0.10, penetration=0.06, clearance=0.03, angle_tol_deg=3.0)
    assert (robot.max_penetration, robot.min_clearance) == (0.06, 0.03)
    one = stability.ContactModel(tol=0.03)
    assert (one.max_penetration, one.min_clearance) == (0.03, 0.03)
    assert (one.replace(tol=0.05).max_penetration, one.replace(tol=0.05).min_clearance) == (0.05, 0.05)
    with pytest.raises(ValueError, match="ContactModel.penetration must be nonnegative"):
        stability.ContactModel(penetration=-0.01)


def test_dedupe_keeps_first_occurrences_even_when_hashes_collide(monkeypatch):
    rng = np.random.default_rng(0)
    keys = rng.integers(0, 4, size=(500, 5))  # many repeated rows
    _, first = np.unique(keys, axis=0, return_index=True)
    assert np.array_equal(placements._first_occurrences(keys), np.sort(first))
    monkeypatch.setattr(placements, "_HASH", np.zeros(8, np.int64))  # every row collides: the exact fallback
    assert np.array_equal(placements._first_occurrences(keys), np.sort(first))
