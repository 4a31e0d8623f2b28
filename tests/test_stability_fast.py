"""The one-pass fast path of the public check against the general path (validation + equilibrium_matrices)."""

import importlib

import numpy as np
import pytest

from bbrl import bench, stability
from bbrl.geometry import Block, Pose
from bbrl.stability import ContactModel

fast = importlib.import_module("bbrl.stability.fast")  # bbrl.stability.check is the function, so by name

MODELS = [ContactModel(), ContactModel(side_mu=0.0, tol=1e-3, angle_tol_deg=1.0, min_margin=0.02)]


def sq(x, z, theta=0.0):
    return Block("square", Pose(x, z, theta)).polygon


def trapezoid(x, centroid_height, theta):
    return Block("trapezoid", Pose(x, centroid_height * np.sqrt(3) / 2, theta)).polygon


def general(polys, contact):
    """The general path: validate polygon by polygon, find contacts and assemble with the geometry module."""
    return stability.equilibrium_matrices(stability.validate_polygons(polys, contact.tol), contact)


def assert_identical(a, b):
    """Entry for entry, signed zeros included, and the interfaces in the same order."""
    for x, y in [(a.A, b.A), (a.w, b.w), (a.h, b.h)] + [
        (getattr(a.interfaces, f), getattr(b.interfaces, f)) for f in ("a", "b", "p0", "p1", "normal")
    ]:
        assert x.shape == y.shape
        assert np.ascontiguousarray(x).tobytes() == np.ascontiguousarray(y).tobytes()
    assert a.unsupported == b.unsupported


def random_stacks(n_stacks, seed):
    """Random towers of squares and trapezoids (some rotated 180°), each block flush on the one below."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_stacks):
        polys, z = [], 0.0
        for _ in range(int(rng.integers(1, 13))):
            shape = str(rng.choice(["square", "trapezoid"]))
            flip = shape == "trapezoid" and rng.random() < 0.5
            h = 1.0 if shape == "square" else np.sqrt(3) / 2
            dz = 0.5 if shape == "square" else (5 if flip else 4) * h / 9
            poly = Block(shape, Pose(float(rng.uniform(-0.6, 0.6)), z + dz, 180.0 if flip else 0.0)).polygon
            polys.append(poly)
            z += h
        out.append(polys)
    return out


def test_fast_matrices_equal_the_general_paths_entry_for_entry():
    families = [p for fams in bench.check_assemblies(15).values() for _, p in fams]
    for polys in families + random_stacks(60, seed=1):
        for contact in MODELS:
            for given in (polys, [p.tolist() for p in polys], [p[::-1] for p in polys]):  # clockwise too
                system = fast.system(given, contact)
                assert system is not None
                assert_identical(system, general(given, contact))


def test_side_by_side_and_corner_contacts_equal_the_general_path(monkeypatch):
    # blocks side by side (vertical contacts), a block on two, a diamond on its corner (which the first
    # polygon's axes do not separate from the square below: the general overlap test decides that pair)
    diamond = sq(0, 1 + np.sqrt(0.5), 45.0)
    cases = [
        [sq(0, 0.5), sq(1, 0.5), sq(0.5, 1.5)],
        [sq(0, 0.5), sq(2, 0.5), sq(1, 1.5), sq(1, 0.5)],
        [diamond, sq(0, 0.5)],
        [sq(0, 0.5), diamond],
        [trapezoid(0, 4 / 9, 0), trapezoid(1.5, 5 / 9, 180)],  # leg to leg
    ]
    exact_tests = []
    general_test = fast.geo.separation_exceeds
    monkeypatch.setattr(fast.geo, "separation_exceeds", lambda *a, **k: exact_tests.append(a) or general_test(*a, **k))
    for polys in cases:
        for contact in MODELS:
            system = fast.system(polys, contact)
            assert system is not None
            assert_identical(system, general(polys, contact))
    assert exact_tests  # the diamond's pair went to the general test


@pytest.mark.parametrize(
    "polys",
    [
        [[[0, 0], [0.5, 0], [1, 0], [1, 1], [0, 1]]],  # a vertex on an edge: merged by the general path
        [[[0, 0], [2, 0], [1, 0.5], [2, 1], [0, 1]]],  # reflex
        [[[0, -0.1], [1, -0.1], [1, 1], [0, 1]]],  # below the floor
        [[[0, 0], [1, 0], [1, 1], [0, 1]], [[0.5, 0], [1.5, 0], [1.5, 1], [0.5, 1]]],  # overlapping
        [[[0, 0], [1, 0], [1, float("nan")], [0, 1]]],
        [[[0, 0], [1, 0], [1, 1], [0, 1]], [[3, 0], [4, 0], [3.5, 1]]],  # mixed vertex counts
        [[[np.cos(t), 1 + np.sin(t)] for t in np.linspace(0, 2 * np.pi, 9)[:-1]]],  # 8 vertices
        [[[0, 0], [1, 0], [2, 0]]],  # zero area
        [],
    ],
)
def test_the_fast_path_leaves_what_needs_a_word_to_the_general_path(polys):
    assert fast.system(polys, ContactModel()) is None


def test_the_fast_path_leaves_insets_and_tiny_tolerances_to_the_general_path():
    polys = [sq(0, 0.5), sq(0.2, 1.5)]
    assert fast.system(polys, ContactModel(inset=0.01)) is None
    assert fast.system(polys, ContactModel(tol=1e-10)) is None
    assert fast.system(polys, ContactModel()) is not None


@pytest.mark.parametrize("depth, overlapping", [(0.999e-6, False), (1.001e-6, True), (0.999e-3, False)])
def test_penetration_at_the_tolerance_is_decided_as_by_the_general_path(depth, overlapping):
    polys = [sq(0, 0.5), sq(0.3, 1.5 - depth)]
    if overlapping:
        assert fast.system(polys, ContactModel()) is None
        with pytest.raises(stability.InvalidAssemblyError, match="polygons 0 and 1 overlap"):
            stability.check(polys)
    else:
        contact = ContactModel(tol=max(1e-6, 2 * depth)) if depth > 1e-5 else ContactModel()
        assert_identical(fast.system(polys, contact), general(polys, contact))


def regular(k, x, z0, size=0.6):
    """A regular k-gon with its bottom face on the line z = z0, counter-clockwise."""
    t = -np.pi / 2 - np.pi / k + 2 * np.pi * np.arange(k) / k  # vertex angles: the bottom face horizontal
    r = size / (2 * np.sin(np.pi / k))
    pts = np.stack([x + r * np.cos(t), r * np.sin(t)], 1)
    return pts - [0.0, pts[:, 1].min() - z0]


@pytest.mark.parametrize("k", [3, 5, 6, 7])
def test_other_vertex_counts_equal_the_general_path_entry_for_entry(k):
    # sums over a polygon's vertices are taken one after the other in both paths (up to 7 vertices)
    rng = np.random.default_rng(k)
    for _ in range(10):
        base = [regular(k, x, 0.0) for x in (-2.0, 0.0, 2.0)]
        top = float(max(p[:, 1].max() for p in base[1:2]))
        polys = [*base, regular(k, float(rng.uniform(-0.2, 0.2)), top)] if k % 2 == 0 else base
        for contact in MODELS:
            system = fast.system(polys, contact)
            assert system is not None
            assert_identical(system, general(polys, contact))
