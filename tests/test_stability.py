"""Rigid-block equilibrium against analytic statics and an independent cvxpy formulation."""

import math

import numpy as np
import pytest

from bbrl import geometry as geo
from bbrl import reference, stability
from bbrl.geometry import Block, Pose
from bbrl.stability import ContactModel
from bbrl.stability import solver as solver_module


def sq(x, z, theta=0.0):
    return Block("square", Pose(x, z, theta)).polygon


def rect(x0, z0, w, h):
    return np.array([[x0, z0], [x0 + w, z0], [x0 + w, z0 + h], [x0, z0 + h]], dtype=float)


def test_block_on_the_floor_is_stable():
    r = stability.check([sq(0, 0.5)])
    assert r.stable and r.status == "stable" and r.n_interfaces == 1


def test_block_in_the_air_is_unstable():
    r = stability.check([sq(0, 1.5)])
    assert not r.stable and r.status == "unstable" and r.margin == 0.0


@pytest.mark.parametrize(
    ("offset", "stable"), [(0.0, True), (0.49, True), (-0.49, True), (0.51, False), (-0.51, False)]
)
def test_square_on_square_tips_past_the_support_edge(offset, stable):
    assert stability.check([sq(0, 0.5), sq(offset, 1.5)]).stable is stable


def harmonic_stack(n, factors):
    """Squares stacked so that block k from the top overhangs the one below by factors[k-1] / (2k)."""
    rel = [f / (2 * k) for k, f in enumerate(factors, start=1)]  # top-down overhangs
    xs = [0.0]
    for d in reversed(rel):  # bottom-up
        xs.append(xs[-1] + d)
    return [sq(x, 0.5 + i) for i, x in enumerate(xs)]


def analytic_stack_stable(polys):
    """A stack of unit squares, each on the one below, stands iff every sub-stack's centroid is over its support."""
    xs = [geo.polygon_centroid(p)[0] for p in polys]
    for k in range(1, len(xs)):
        above = np.mean(xs[k:])
        if abs(above - xs[k - 1]) > 0.5 + 1e-12:
            return False
    return True


def test_harmonic_stack_with_098_offsets_stands():
    polys = harmonic_stack(6, [0.98] * 5)
    assert analytic_stack_stable(polys)
    assert stability.check(polys).stable


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_harmonic_stack_with_one_102_offset_falls(k):
    factors = [0.98] * 5
    factors[k - 1] = 1.02
    polys = harmonic_stack(6, factors)
    truth = analytic_stack_stable(polys)
    assert stability.check(polys).stable is truth
    if k == 1:
        assert truth is False  # the top block alone overhangs by 0.51


def test_exact_harmonic_stack_is_marginally_stable():
    r = stability.check(harmonic_stack(6, [1.0] * 5))
    assert r.stable and r.margin == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_exact_harmonic_stack_with_one_102_offset_falls(k):
    factors = [1.0] * 5
    factors[k - 1] = 1.02
    polys = harmonic_stack(6, factors)
    assert not analytic_stack_stable(polys)
    assert not stability.check(polys).stable


def test_harmonic_stack_with_all_102_offsets_falls():
    polys = harmonic_stack(6, [1.02] * 5)
    assert not analytic_stack_stable(polys)
    assert not stability.check(polys).stable


def plank_on_leg(mu_rect=0.2):
    """A thin 1 x 0.2 plank lying flush on the 60-degree leg of an upright trapezoid."""
    trap = Block("trapezoid", Pose(0.0, geo.TRAPEZOID_HEIGHT * 4 / 9)).polygon
    f = geo.faces(trap[None])
    s, t, n = f.start[0, 1], f.tangent[0, 1], f.normal[0, 1]
    p0 = s
    plank = np.array([p0, p0 + t, p0 + t + mu_rect * n, p0 + mu_rect * n])
    return [trap, plank]


def test_plank_on_a_60_degree_leg_slides_when_mu_is_below_tan_60():
    polys = plank_on_leg()
    tan60 = math.tan(math.radians(60))
    assert not stability.check(polys, ContactModel(mu=tan60 - 0.02)).stable
    assert stability.check(polys, ContactModel(mu=tan60 + 0.02)).stable


def test_trapezoid_resting_on_its_leg_has_the_hand_derived_margin():
    # Trapezoid on its right leg: centroid projects 0.833 along the leg, 0.674 above it.
    poly = Block("trapezoid", Pose(0, 0, 240.0)).polygon
    poly = poly - [0, poly[:, 1].min()]
    r = stability.check([poly], ContactModel(mu=0.8))
    h = geo.TRAPEZOID_HEIGHT
    c = np.array([0.0, 4 * h / 9])
    leg0, leg1 = np.array([1.0, 0.0]), np.array([0.5, h])
    d = leg1 - leg0
    along = float(np.dot(c - leg0, d))
    normal = np.array([d[1], -d[0]])
    height = float(np.dot(leg0 - c, normal))
    expected = min(min(along, 1 - along) / height, 0.8)
    assert r.stable
    assert r.margin == pytest.approx(expected, rel=1e-5)


def test_counterweight_makes_a_cantilever_stand():
    column = sq(0, 0.5)
    plank = rect(-0.3, 1.0, 2.0, 0.5)  # centroid at x = 0.7, past the column edge at 0.5
    weight = rect(-0.3, 1.5, 1.0, 1.0)  # centroid at x = 0.2
    # analytic: plank (w 1.0, x 0.7) + counterweight (w 1.0, x 0.2) -> centroid 0.45 < 0.5
    assert not stability.check([column, plank]).stable
    assert stability.check([column, plank, weight]).stable
    light = rect(-0.3, 1.5, 0.4, 0.4)  # w 0.16 at x -0.1 -> centroid (0.7 - 0.016) / 1.16 = 0.59 > 0.5
    assert not stability.check([column, plank, light]).stable


def test_two_columns_bridged_by_a_plank_stand_and_one_column_does_not():
    left = [sq(-1, 0.5), sq(-1, 1.5)]
    right = [sq(1, 0.5), sq(1, 1.5)]
    plank = rect(-1.5, 2.0, 3.0, 0.5)
    assert stability.check([*left, *right, plank]).stable
    assert not stability.check([*left, plank]).stable


@pytest.mark.parametrize(
    ("w", "h", "mu"), [(1.0, 1.0, 0.8), (2.0, 1.0, 0.8), (1.0, 3.0, 0.8), (1.0, 2.0, 0.3), (0.5, 1.0, 0.8)]
)
def test_margin_of_one_block_is_min_of_aspect_and_friction(w, h, mu):
    r = stability.check([rect(0, 0, w, h)], ContactModel(mu=mu))
    assert r.margin == pytest.approx(min(w / h, mu), rel=1e-6)
    assert r.margin_left == pytest.approx(r.margin_right, rel=1e-6)


def test_margin_of_an_offset_square_is_the_tipping_ratio_of_the_top_block():
    # top block 0.49 right of centre: tips to the right about x = 0.5 when lambda * 0.5 > 0.01
    r = stability.check([sq(0, 0.5), sq(0.49, 1.5)])
    assert r.margin_right == pytest.approx(0.02, abs=1e-6)
    assert r.margin == pytest.approx(0.02, abs=1e-6)


def test_margin_is_zero_when_marginally_stable():
    r = stability.check([sq(0, 0.5), sq(0.5, 1.5)])
    assert r.stable and r.margin == pytest.approx(0.0, abs=1e-6)


def test_the_margin_lp_reports_its_outcome_and_the_check_its_verdict():
    # margins() says whether its LP found an optimum (an LP outcome); only check() says "stable"
    system = stability.equilibrium_matrices(np.stack([rect(0, 0, 1, 2)]), ContactModel())
    assert stability.margins(system) == (stability.LP_SOLVED, pytest.approx(0.5), pytest.approx(0.5))
    loose = stability.equilibrium_matrices(np.stack([sq(0, 1.5)]), ContactModel())
    assert stability.margins(loose)[0] == stability.LP_INFEASIBLE
    assert stability.check([sq(0, 1.5)]).status == stability.UNSTABLE


def test_clockwise_polygons_are_reoriented():
    cw = sq(0, 0.5)[::-1]
    assert stability.check([cw]).stable


@pytest.mark.parametrize(
    ("polys", "message"),
    [
        ([[[0, 0], [1, 0]]], "at least 3 vertices"),
        ([[[0, 0], [1, 0], [2, 0]]], "zero area"),
        ([[[0, 0], [2, 0], [1, 0.2], [2, 1], [0, 1]]], r"polygon 0: not convex \(reflex vertex at \(1, 0.2\)\)"),
        ([[[0, 0], [1, 0], [1, float("nan")], [0, 1]]], "NaN"),
        ([[[0, -0.5], [1, -0.5], [1, 0.5], [0, 0.5]]], "below the floor"),
        ([sq(0, 0.5).tolist(), sq(0.5, 0.5).tolist()], "overlap"),
        ("nope", "list of polygons"),
    ],
)
def test_invalid_assemblies_raise_a_specific_error(polys, message):
    with pytest.raises(stability.InvalidAssemblyError, match=message):
        stability.check(polys)


def random_stacks(n, seed):
    """Random towers of squares and trapezoids (upright or inverted), each block flush on the one below."""
    rng = np.random.default_rng(seed)
    h = geo.TRAPEZOID_HEIGHT
    kinds = [
        ("square", 0.0, 1.0, 0.5, 1.0),
        ("trapezoid", 0.0, h, 4 * h / 9, 2.0),
        ("trapezoid", 180.0, h, 5 * h / 9, 1.0),
    ]
    out = []
    while len(out) < n:
        polys = []
        for tower_x in rng.choice([-3.0, 0.0, 3.0], size=rng.integers(1, 3), replace=False):
            z, x, top = 0.0, tower_x, None
            for _ in range(rng.integers(1, 6)):
                shape, theta, height, below_c, bottom = kinds[rng.integers(3)]
                span = (top if top is not None else 4.0) / 2 + bottom / 2
                x = x + rng.uniform(-span, span) * 0.9
                polys.append(Block(shape, Pose(x, z + below_c, theta)).polygon)
                z += height
                top = {("square", 0.0): 1.0, ("trapezoid", 0.0): 1.0, ("trapezoid", 180.0): 2.0}[(shape, theta)]
        try:
            stability.validate_polygons([p.tolist() for p in polys])
        except stability.InvalidAssemblyError:
            continue
        out.append(polys)
    return out


def test_nnls_path_agrees_with_independent_cvxpy_formulation_on_random_stacks():
    stacks = random_stacks(300, seed=1)
    ours = [stability.check(p, margin=False).stable for p in stacks]
    ref = [reference.is_stable(p) for p in stacks]
    assert ours == ref
    assert 30 < sum(ours) < 270  # both outcomes are well represented


def test_clarabel_lp_path_agrees_with_nnls_on_random_stacks():
    for polys in random_stacks(150, seed=2):
        system = stability.equilibrium_matrices(polys, ContactModel(mu=0.8))
        nn, _ = stability.feasibility(system.A, system.w)
        lp, _ = stability.feasibility_lp(system.A, system.w)
        assert nn == lp


def test_margins_agree_with_independent_cvxpy_formulation():
    checked = 0
    for polys in random_stacks(60, seed=3):
        r = stability.check(polys)
        if not r.stable:
            continue
        assert r.margin_right == pytest.approx(reference.margin(polys, direction=1.0), abs=1e-5)
        assert r.margin_left == pytest.approx(reference.margin(polys, direction=-1.0), abs=1e-5)
        checked += 1
    assert checked >= 10


def test_solver_failure_is_a_status_not_a_crash(monkeypatch):
    def broken_nnls(*args, **kwargs):
        raise RuntimeError("Maximum number of iterations reached")

    class BrokenSolver:
        def __init__(self, *args, **kwargs):
            raise ValueError("numerical trouble")

    monkeypatch.setattr(solver_module, "nnls", broken_nnls)
    monkeypatch.setattr(solver_module.clarabel, "DefaultSolver", BrokenSolver)
    r = stability.check([sq(0, 0.5), sq(0, 1.5)])
    assert r.status == "solver_failure" and not r.stable


def test_context_candidate_check_matches_full_check():
    base = [sq(-1, 0.5), sq(1, 0.5), sq(-1, 1.5)]
    ctx = stability.StabilityContext(np.stack(base))
    for cand in [sq(-0.5, 2.5), sq(-1.6, 2.5), sq(0, 1.5), sq(3, 0.5), sq(1.0, 1.5), sq(1.6, 1.5)]:
        ok, _ = ctx.check_candidate(cand)
        assert ok == stability.check([*base, cand], margin=False).stable


def test_block_leaning_on_a_steep_face_only_is_unstable_despite_scipy_nnls_bug():
    # Regression: on this assembly scipy's nnls returned a suboptimal point with rnorm = 0.0
    # (scipy/scipy#25389), which read as "stable". The candidate touches only a face whose
    # normal is 60 degrees from vertical, outside its friction cone (38.7 degrees): it slides.
    from bbrl.placements import enumerate_candidates

    base = np.stack(
        [
            Block("square", Pose(-1.5, 0.5, 0.0)).polygon,
            Block("trapezoid", Pose(-0.33333333333333315, 0.6735753140545634, 120.0)).polygon,
            Block("trapezoid", Pose(4.166666666666667, 0.6735753140545634, 120.0)).polygon,
        ]
    )
    c = enumerate_candidates(base, geo.SHAPE_NAMES)
    (i,) = np.nonzero(np.isclose(c.pose, [1 / 3, 1.058475493514314, 300.0]).all(1))[0]
    polys = [*base, c.polygon[i]]
    assert not reference.is_stable(polys)
    assert not stability.check(polys, margin=False).stable
    ctx = stability.StabilityContext(base)
    assert ctx.check_candidate(c.polygon[i]) == (False, "unstable")


def test_contact_inset_rejects_a_block_on_the_tipping_limit_but_not_a_safe_one():
    marginal = [sq(0, 0.5), sq(0.5, 1.5)]  # centroid exactly over the support's edge
    safe = [sq(0, 0.5), sq(0.3, 1.5)]
    assert stability.check(marginal, margin=False).stable
    assert not stability.check(marginal, ContactModel(inset=0.05), margin=False).stable
    assert stability.check(safe, ContactModel(inset=0.05), margin=False).stable
    ctx = stability.StabilityContext(np.stack([sq(0, 0.5)]), ContactModel(inset=0.05))
    assert ctx.check_candidate(sq(0.5, 1.5))[0] is False and ctx.check_candidate(sq(0.3, 1.5))[0] is True


def test_candidate_k_sees_its_contact_with_placed_block_k():
    # Regression: candidates and placed blocks were numbered from 0 alike, so candidate k's
    # contact with block k was dropped as a "self-contact".
    base = np.stack([sq(-2, 0.5), sq(2, 0.5)])
    ctx = stability.StabilityContext(base)
    cands = np.stack([sq(-2.2, 1.5), sq(2.2, 1.5)])  # candidate 0 on block 0, candidate 1 on block 1
    ifs = ctx.candidate_interfaces(cands)
    assert sorted(zip(ifs.a.tolist(), ifs.b.tolist(), strict=True)) == [(0, 0), (1, 1)]
    assert ctx.check_candidates(cands)[0].tolist() == [True, True]


def test_min_margin_criterion_agrees_with_the_margin_lp_on_random_stacks():
    # Robust stability with min_margin m means: the structure resists a horizontal acceleration m·g
    # both ways, i.e. the LP margin (independent truth: the clarabel LP) is at least m.
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(60):
        offsets = rng.uniform(-0.45, 0.45, int(rng.integers(1, 5)))
        polys = [sq(0, 0.5)]
        for k, o in enumerate(offsets):
            polys.append(sq(float(polys[-1][:, 0].mean() + o), 1.5 + k))
        lp = stability.check(polys, ContactModel())
        if not lp.stable:
            continue
        for m in (0.02, 0.1, 0.3):
            if abs(lp.margin - m) < 1e-6:
                continue
            robust = stability.check(polys, ContactModel(min_margin=m), margin=False).stable
            assert robust == (lp.margin >= m), (offsets, m, lp.margin)
            checked += 1
    assert checked > 60


def test_context_with_min_margin_matches_the_full_robust_check():
    base = [sq(0, 0.5), sq(0.3, 1.5)]
    contact = ContactModel(min_margin=0.1)
    ctx = stability.StabilityContext(np.stack(base), contact)
    for dx in np.linspace(-0.9, 0.9, 19):
        cand = sq(0.3 + float(dx), 2.5)
        ok, _ = ctx.check_candidate(cand)
        assert ok == stability.check([*base, cand], contact, margin=False).stable, dx


def test_a_knife_edge_is_stable_under_plain_rbe_but_not_under_a_minimum_margin():
    knife = [sq(0, 0.5), sq(0.5, 1.5)]  # centroid exactly over the support's edge
    assert stability.check(knife, ContactModel(), margin=False).stable
    assert not stability.check(knife, ContactModel(min_margin=0.01), margin=False).stable


def test_a_block_wedged_between_parallel_walls_needs_side_friction_that_nothing_squeezes():
    # Plain RBE may press the walls on the block with any force, so friction carries it; placed side by
    # side, nothing squeezes it, and the rigid-body engine drops it (tests/test_world.py's engine, here too).
    wedge = [sq(-1, 0.5), sq(-1, 1.5), sq(1, 0.5), sq(1, 1.5), sq(0, 1.5)]
    assert stability.check(wedge, ContactModel(), margin=False).stable
    assert not stability.check(wedge, ContactModel(side_mu=0.0), margin=False).stable
    from bbrl.world import DEFAULT_SETTINGS, World

    world = World(DEFAULT_SETTINGS)
    for p in wedge:
        c = p.mean(0)
        st = world.place(Block("square", Pose(float(c[0]), float(c[1]), 0.0)))
    assert st.fallen == (4,)


def test_side_friction_applies_only_to_contacts_between_vertical_faces():
    normals = np.array([[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0], [np.cos(np.radians(60)), np.sin(np.radians(60))]])
    np.testing.assert_array_equal(ContactModel(mu=0.8, side_mu=0.0).friction(normals), [0.8, 0.0, 0.0, 0.8])
    assert ContactModel(mu=0.5).side_mu == 0.5  # default: the paper's RBE, one coefficient


def test_side_normal_z_makes_every_face_steeper_than_its_angle_a_side_contact():
    # the 60-degree faces of a trapezoid have |normal_z| = cos 60 = 0.5; a 50-degree slope has cos 50 = 0.643
    deg = np.radians([0.0, 90.0, 60.0, 120.0, 50.0])  # the face's angle to the horizontal
    normals = np.stack([np.sin(deg), np.cos(deg)], 1)
    flat_only = ContactModel(mu=0.8, side_mu=0.0, side_normal_z=0.55)
    np.testing.assert_array_equal(flat_only.friction(normals), [0.8, 0.0, 0.0, 0.0, 0.8])
    with pytest.raises(ValueError, match="side_normal_z must lie in"):
        ContactModel(side_normal_z=1.5)


#: Two 60-degree supports (a trapezoid at 240 degrees on the left; on the right one at 120 degrees, or an upright one)
#: and an inverted trapezoid between them, with their corners (block units) for the hand computations below.
_H = math.sqrt(3) / 2  # a trapezoid's height; its centroid lies 4/9 of it above the long face
LEFT_60 = Block("trapezoid", Pose(-7 / 6, 7 * _H / 9, 240.0))
RIGHT_SYMMETRIC = Block("trapezoid", Pose(5 / 3, 7 * _H / 9, 120.0))
RIGHT_LOW = Block("trapezoid", Pose(1.5, 4 * _H / 9, 0.0))
KEYSTONE = Block("trapezoid", Pose(0.25, _H / 2 + 5 * _H / 9, 180.0))
ROBUST_FLAT = dict(side_mu=0.0, min_margin=0.02, tol=1e-3, angle_tol_deg=1.0)


def _engine_stands(blocks) -> bool:
    """Independent truth: the blocks placed one by one, exactly, in the rigid-body engine."""
    from bbrl.certify import stands
    from bbrl.world import DEFAULT_SETTINGS

    return stands(blocks, DEFAULT_SETTINGS)[0]


def test_the_keystone_fixtures_have_the_corners_the_hand_computations_use():
    h = _H
    corners = {
        LEFT_60: [[-1.0, 2 * h], [-2.0, 0.0], [-1.0, 0.0], [-0.5, h]],
        RIGHT_SYMMETRIC: [[2.5, 0.0], [1.5, 2 * h], [1.0, h], [1.5, 0.0]],
        RIGHT_LOW: [[0.5, 0.0], [2.5, 0.0], [2.0, h], [1.0, h]],
        KEYSTONE: [[1.25, 1.5 * h], [-0.75, 1.5 * h], [-0.25, 0.5 * h], [0.75, 0.5 * h]],
    }
    for block, want in corners.items():
        np.testing.assert_allclose(block.polygon, want, atol=1e-9)


def test_a_keystone_wedged_symmetrically_between_60_degree_faces_stands_on_normal_forces_alone():
    # hand-computed: the two contacts (the upper half of each slanted face) are mirror images about x = 0.25, the
    # keystone's centroid; two normal forces N at 30 degrees from vertical balance the weight W with N = W, and their
    # lines of action meet on the weight's line with room on both contacts
    blocks = [LEFT_60, RIGHT_SYMMETRIC, KEYSTONE]
    polys = [b.polygon for b in blocks]
    assert stability.check(polys, ContactModel(**ROBUST_FLAT, side_normal_z=0.55), margin=False).stable
    assert _engine_stands(blocks)


def test_an_asymmetric_keystone_needs_friction_on_its_slanted_faces():
    # contacts over the upper half of the left face and the lower half of the right one: the two normal forces'
    # lines of action cross the weight's line x = 0.25 at z in [1.299, 1.877] (left) and [0.722, 1.299] (right), so
    # they meet only at the contacts' ends, a knife edge (margin 0): infeasible without friction on the slanted
    # faces, feasible with it (mu 0.8). The engine keeps it standing: the rule's known false rejection.
    blocks = [LEFT_60, RIGHT_LOW, KEYSTONE]
    polys = [b.polygon for b in blocks]
    assert stability.check(polys, ContactModel(**ROBUST_FLAT, side_normal_z=0.05), margin=False).stable
    assert not stability.check(polys, ContactModel(**ROBUST_FLAT, side_normal_z=0.55), margin=False).stable
    knife = stability.check(polys, ContactModel(side_mu=0.0, side_normal_z=0.55, tol=1e-3, angle_tol_deg=1.0))
    assert knife.stable and knife.margin < 1e-6  # plain RBE without slanted friction: exactly on the knife edge
    assert _engine_stands(blocks)


def test_a_redundant_vertex_on_an_edge_or_a_repeated_vertex_is_merged():
    square = sq(0, 0.5)
    on_edge = [square[0], [0.0, 0.0], *square[1:]]  # a fifth vertex in the middle of the bottom face
    repeated = [*square, square[-1], square[0]]  # the last vertex twice and the ring closed
    (merged,) = stability.validate_polygons([on_edge])
    np.testing.assert_array_equal(merged, square)
    plain = stability.check([square, sq(0.3, 1.5)])
    for poly in (on_edge, repeated, on_edge[::-1]):
        r = stability.check([poly, sq(0.3, 1.5)])
        assert (r.stable, r.n_interfaces) == (plain.stable, plain.n_interfaces)
        assert r.margin == pytest.approx(plain.margin, abs=1e-9)


def test_an_array_of_polygons_each_with_a_redundant_vertex_is_checked_as_the_merged_polygons():
    # equal vertex counts (one (n, 5, 2) array) but every polygon has a vertex on an edge: merged, not rejected
    clean = [sq(0, 0.5), sq(0.3, 1.5), sq(0.1, 2.5)]
    padded = np.stack([np.insert(p, 1, (p[0] + p[1]) / 2, axis=0) for p in clean])
    for contact in (ContactModel(), ContactModel(side_mu=0.0, min_margin=0.02)):
        r, ref = stability.check(padded, contact), stability.check(clean, contact)
        assert (r.stable, r.status, r.n_interfaces) == (ref.stable, ref.status, ref.n_interfaces)
        assert r.margin == pytest.approx(ref.margin, abs=1e-9)


def test_a_reflex_vertex_is_rejected_with_its_polygon_index():
    dart = [[0, 0], [2, 0], [1, 0.5], [2, 1], [0, 1]]
    with pytest.raises(stability.InvalidAssemblyError, match=r"polygon 1: not convex \(reflex vertex at \(1, 0.5\)\)"):
        stability.check([sq(-3, 0.5), dart])
    spike = [[0, 0], [1, 0], [1, 1], [1, 2], [1, 1], [0, 1]]  # doubles back along a line: not convex either
    with pytest.raises(stability.InvalidAssemblyError, match="polygon 0: not convex"):
        stability.check([spike])


def test_check_takes_the_same_decisions_on_arrays_lists_and_mixed_vertex_counts():
    # The one-array path (equal vertex counts) and the polygon-by-polygon path give identical results.
    for polys in random_stacks(40, seed=4):
        as_lists = [p.tolist() for p in polys]
        padded = [[*p[:1].tolist(), ((p[0] + p[1]) / 2).tolist(), *p[1:].tolist()] if k == 0 else p.tolist()
                  for k, p in enumerate(polys)]  # fmt: skip
        a = stability.check(np.stack(polys))
        b = stability.check(as_lists)
        c = stability.check(padded)  # a merged fifth vertex sends it down the general path
        assert a == b
        assert (c.stable, c.status, c.n_interfaces) == (a.stable, a.status, a.n_interfaces)
        assert c.margin == pytest.approx(a.margin, abs=1e-7)


def test_the_compiled_nnls_returns_exactly_what_scipys_public_nnls_returns():
    from scipy.optimize import nnls as public_nnls

    rng = np.random.default_rng(3)
    for m, n in [(3, 4), (12, 20), (30, 44), (9, 4)]:
        A = rng.normal(size=(n, m)).T  # a transposed (not C-contiguous) view, as StabilityContext passes
        w = rng.normal(size=m)
        x, rnorm = solver_module.nnls(A, w, 50 * n)
        x_pub, rnorm_pub = public_nnls(A, w, maxiter=50 * n)
        assert np.array_equal(x, x_pub) and rnorm == rnorm_pub
    A = rng.normal(size=(30, 40))
    with pytest.raises(RuntimeError, match="Maximum number of iterations"):  # as the public function says
        solver_module.nnls(A, A @ np.abs(rng.normal(size=40)), 1)


def test_block_columns_equal_the_general_column_writer():
    # block_columns (every block present, in order) against interface_columns with the blocks' rows shuffled
    rng = np.random.default_rng(5)
    for polys in random_stacks(30, seed=6):
        system = stability.equilibrium_matrices(np.stack(polys), ContactModel(side_mu=0.0))
        n = len(polys)
        order = rng.permutation(n)
        mu = ContactModel(side_mu=0.0).friction(system.interfaces.normal)
        cols = stability.interface_columns(system.interfaces, geo.polygon_centroids(np.stack(polys)),
                                           order * 3, 3 * n, mu)  # fmt: skip
        rows = (order[:, None] * 3 + np.arange(3)).ravel()
        assert np.array_equal(cols[rows], system.A)


def test_overlaps_are_reported_for_the_first_pair_in_index_order():
    polys = [sq(0, 0.5), sq(3, 0.5), sq(3.5, 0.5), sq(0.5, 0.5)]  # pairs (0, 3) and (1, 2) overlap
    with pytest.raises(stability.InvalidAssemblyError, match="polygons 0 and 3 overlap"):
        stability.check(polys)
    tri = [[5.0, 0.0], [6.0, 0.0], [5.5, 1.0]]
    with pytest.raises(stability.InvalidAssemblyError, match="polygons 1 and 2 overlap"):
        stability.check([sq(-3, 0.5), tri, [[5.2, 0.0], [6.2, 0.0], [6.2, 1.0], [5.2, 1.0]]])


def test_cone_certificates_never_contradict_nnls():
    # bbrl.stability.cone decides small problems without NNLS only where NNLS would say the same.
    from bbrl.stability import cone

    rng = np.random.default_rng(0)
    decided = 0
    for c in (2, 4, 8, 12):
        cols = rng.normal(size=(400, c, 3))
        cols[:100, :, 1] = np.abs(cols[:100, :, 1])  # cones around +z: loads near their boundary
        loads = np.array([[0.0, 1.0, 0.0], [0.3, 1.0, 0.0], [-0.3, 1.0, 0.0]])
        verdict = cone.decide(cols, loads)
        for g in range(len(cols)):
            truth = all(stability.feasibility(cols[g].T, w)[0] == "stable" for w in loads)
            if verdict[g] == cone.FEASIBLE:
                assert truth
            elif verdict[g] == cone.INFEASIBLE:
                assert not truth
        decided += int((verdict != cone.UNKNOWN).sum())
    assert decided > 0.9 * 1600


def test_pivoted_margins_equal_cvxpys_on_many_stacks_and_mus():
    # the certified simplex pivots (bbrl.stability.vertex) against the independent cvxpy LP, where they decide
    checked = 0
    for k, polys in enumerate(random_stacks(40, seed=11)):
        mu = (0.3, 0.8)[k % 2]
        r = stability.check(polys, ContactModel(mu=mu))
        if not r.stable:
            continue
        for direction, ours in ((1.0, r.margin_right), (-1.0, r.margin_left)):
            assert ours == pytest.approx(reference.margin(polys, mu=mu, direction=direction), abs=1e-6)
        checked += 1
    assert checked >= 10


def test_margins_fall_back_to_clarabel_where_the_pivots_cannot_certify(monkeypatch):
    # a 1 x 2 block on the floor: margin min(w / h, mu) = 0.5 each way, by the pivots and by clarabel alone
    system = stability.equilibrium_matrices(np.stack([rect(0, 0, 1, 2)]), ContactModel())
    assert stability.margins(system) == (stability.LP_SOLVED, 0.5, 0.5)  # exact: a vertex, not an interior point
    monkeypatch.setattr(solver_module, "vertex_margins", lambda *args: None)
    outcome, right, left = stability.margins(system)
    assert outcome == stability.LP_SOLVED and right == pytest.approx(0.5, abs=1e-7) and left == pytest.approx(0.5)


def test_pivots_start_from_a_degenerate_nnls_point_and_from_one_given():
    # a centred square's weight is carried by two of its four rays (support 2 of 3 rows): the basis is completed.
    # Two squares, the top one 0.49 right: to the right the top block tips about x = 0.5, lambda = 0.01 / 0.5;
    # to the left the pair tips about (-0.5, 0): their centroid (0.245, 1) gives lambda = 0.745 (< mu, < 1.0 of
    # the top block alone)
    from bbrl.stability import vertex

    square = stability.equilibrium_matrices(np.stack([sq(0, 0.5)]), ContactModel(mu=0.8))
    x0 = np.zeros(4)
    x0[[0, 3]] = 0.5  # (p0, n + mu t) and (p1, n - mu t): equal halves, no net moment or side force
    assert np.allclose(square.A @ x0, square.w)
    assert vertex.vertex_margins(square.A, square.h, square.w, x0, 100.0) == pytest.approx((0.8, 0.8), abs=1e-12)
    pair = stability.equilibrium_matrices(np.stack([sq(0, 0.5), sq(0.49, 1.5)]), ContactModel())
    _, _, x = solver_module.feasible_point(pair.A, pair.w)
    right, left = vertex.vertex_margins(pair.A, pair.h, pair.w, x, 100.0)
    assert right == pytest.approx(0.02, abs=1e-12) and left == pytest.approx(0.745, abs=1e-12)


def test_check_refuses_overlap_beyond_the_penetration_allowance_not_the_contact_distance():
    # Two unit squares on the floor, the right one 0.04 into the left one (noise pushed them together).
    pair = [geo.box_polygon(0.0, 0.5, 1.0), geo.box_polygon(0.96, 0.5, 1.0)]
    with pytest.raises(stability.InvalidAssemblyError, match="polygons 0 and 1 overlap"):
        stability.check(pair, ContactModel(tol=0.03, angle_tol_deg=3.0))  # penetration follows tol: 0.03
    # The same contact distance with its own penetration allowance of 0.06: valid, and each square
    # stands on the floor (statics by hand: centroid over its own base).
    assert stability.check(pair, ContactModel(tol=0.03, penetration=0.06, angle_tol_deg=3.0)).stable
    with pytest.raises(stability.InvalidAssemblyError, match="polygons 0 and 1 overlap"):
        stability.check(pair, ContactModel(tol=0.10, penetration=0.03, angle_tol_deg=3.0))


def test_learned_structures_that_friction_on_slanted_faces_holds_fall_in_the_engine_and_the_default_rejects_them():
    # tests/data/slanted_friction_falls.json: two learned solutions (t06, t14) that a policy trained under
    # side_normal_z 0.05 found. Under that rule every prefix is robust-stable; the engine (independent truth) drops
    # a block; side_normal_z 0.55 (the physics=robust default) rejects a prefix up to the block that falls.
    import json
    from pathlib import Path

    from bbrl.certify import stands
    from bbrl.config import physics_preset
    from bbrl.world import DEFAULT_SETTINGS

    data = json.loads((Path(__file__).parent / "data" / "slanted_friction_falls.json").read_text())
    default = physics_preset("robust").contact
    assert default.side_normal_z == 0.55
    slanted = default.replace(side_normal_z=0.05)
    for s in data["structures"]:
        blocks = [Block(p["shape"], Pose(p["x"], p["z"], p["theta"])) for p in s["placements"]]
        falls_at = s["engine_falls_at_block"]
        assert stands(blocks, DEFAULT_SETTINGS) == (False, falls_at - 1), s["task"]

        def prefix_stable(contact, k, blocks=blocks):
            return stability.check([b.polygon for b in blocks[:k]], contact, margin=False).stable

        assert all(prefix_stable(slanted, k) for k in range(1, len(blocks) + 1)), s["task"]
        assert not all(prefix_stable(default, k) for k in range(1, falls_at + 1)), s["task"]
