"""Statically determinate assemblies certified by two linear solves: the verdicts and margins NNLS gives."""

import importlib

import numpy as np
import pytest

from bbrl import bench, stability
from bbrl.geometry import Block, Pose
from bbrl.stability import ContactModel, determinate, vertex

solver = importlib.import_module("bbrl.stability.solver")
fast = importlib.import_module("bbrl.stability.fast")

MODELS = [
    ContactModel(),
    ContactModel(mu=0.3),
    ContactModel(min_margin=0.05),
    ContactModel(side_mu=0.0, min_margin=0.02),
]


def towers(n_towers, seed, least=determinate.MIN_BLOCKS):
    """Random towers of squares and trapezoids (some turned over), each flush on the one below; many topple."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_towers):
        polys, z = [], 0.0
        for _ in range(int(rng.integers(least, 13))):
            shape = str(rng.choice(["square", "trapezoid"]))
            flip = shape == "trapezoid" and rng.random() < 0.5
            h = 1.0 if shape == "square" else np.sqrt(3) / 2
            dz = 0.5 if shape == "square" else (5 if flip else 4) * h / 9
            polys.append(Block(shape, Pose(float(rng.uniform(-0.45, 0.45)), z + dz, 180.0 if flip else 0.0)).polygon)
            z += h
        out.append(polys)
    return out


def by_nnls(monkeypatch, polys, contact):
    """The check with the determinate certificate switched off: NNLS decides every load."""
    with monkeypatch.context() as m:
        m.setattr(determinate, "interface_forces", lambda A: None)
        return stability.check(polys, contact)


def test_determinate_verdicts_and_margins_are_those_of_nnls(monkeypatch):
    stable = unstable = 0
    rng = np.random.default_rng(4)
    jittered = [[p + rng.normal(0, 1e-7, p.shape) for p in polys] for polys in towers(20, seed=5)]  # not quite flush
    for polys in towers(60, seed=3) + jittered + [p for fams in bench.check_assemblies(15).values() for _, p in fams]:
        for contact in MODELS:
            ours, truth = stability.check(polys, contact), by_nnls(monkeypatch, polys, contact)
            assert (ours.stable, ours.status, ours.n_interfaces) == (truth.stable, truth.status, truth.n_interfaces)
            assert ours.margin == pytest.approx(truth.margin, abs=1e-12)
            assert ours.margin_right == pytest.approx(truth.margin_right, abs=1e-12)
            assert ours.margin_left == pytest.approx(truth.margin_left, abs=1e-12)
            stable += ours.stable
            unstable += not ours.stable
    assert stable > 100 and unstable > 50  # both verdicts were exercised


def test_a_stable_stack_needs_no_nnls(monkeypatch):
    polys = [Block("square", Pose(0.1 * (i % 2), i + 0.5, 0.0)).polygon for i in range(10)]
    calls = []
    monkeypatch.setattr(solver, "feasible_point", lambda *a: calls.append(a) or pytest.fail("NNLS called"))
    for contact in (ContactModel(), ContactModel(min_margin=0.05)):
        result = stability.check(polys, contact, margin=False)
        assert result.stable and result.residual <= 1e-12
    assert not calls


def test_the_certificate_is_a_basic_solution_of_the_equilibrium():
    polys = bench.check_assemblies(10)[10][1][1]  # the 10-block trapezoid stack
    system = fast.system(polys, ContactModel())
    forces = determinate.interface_forces(system.A)
    assert forces is not None
    x, res = determinate.basic_point(system.A, forces, system.w, solver.RTOL)
    support = np.nonzero(x)[0]
    assert (x >= 0).all() and len(support) == system.A.shape[0]  # a vertex: one column per row
    assert np.linalg.matrix_rank(system.A[:, support]) == len(support)
    assert np.linalg.norm(system.A @ x - system.w) <= 1e-12 * np.linalg.norm(system.w)


def test_indeterminate_singular_and_small_systems_are_left_to_nnls():
    arch = bench.check_assemblies(10)[10][3][1]  # 11 interfaces on 10 blocks
    assert determinate.interface_forces(fast.system(arch, ContactModel()).A) is None
    small = bench.check_assemblies(10)[determinate.MIN_BLOCKS - 1][0][1]
    assert determinate.interface_forces(fast.system(small, ContactModel()).A) is None
    # no friction at all: each interface's two rays at an end coincide, the force matrix is singular
    stack = bench.check_assemblies(10)[10][0][1]
    assert determinate.interface_forces(fast.system(stack, ContactModel(mu=0.0)).A) is None


def test_tilted_contacts_are_certified_on_the_columns_of_a(monkeypatch):
    # blocks turned by up to 0.03°: friction's moment differs between the ends of a contact, the
    # rays written from the interface forces leave a residual, and the basis is solved on A's columns
    contact = ContactModel(tol=1e-3, angle_tol_deg=1.0)
    rng = np.random.default_rng(0)
    residuals = []
    measured = determinate._residual
    monkeypatch.setattr(determinate, "_residual", lambda *a: residuals.append(measured(*a)) or residuals[-1])
    for _ in range(10):
        tilts = rng.uniform(-0.03, 0.03, 8)
        polys = [
            Block("square", Pose(float(rng.uniform(-0.2, 0.2)), k + 0.5, float(t))).polygon for k, t in enumerate(tilts)
        ]
        ours, truth = stability.check(polys, contact), by_nnls(monkeypatch, polys, contact)
        assert ours.stable and truth.stable
        assert ours.margin == pytest.approx(truth.margin, abs=1e-12)
    assert max(residuals) > 1e-6 > min(residuals)  # the first try failed, the basis solve certified


def test_a_start_off_by_more_than_rounding_is_solved_on_the_basis():
    # friction's moment made to differ between the ends of every contact by 1e-8: the rays written from
    # the interface forces would pass RTOL, but an inexact start costs the margin pivots their certificate
    polys = [Block("square", Pose(0.1 * (k % 3), k + 0.5, 0.0)).polygon for k in range(8)]
    system = fast.system(polys, ContactModel())
    A = system.A.copy()
    A[2::3, 2::4] += 1e-8  # the moment of ray p1 + of every interface, on every block
    x, res = determinate.basic_point(A, determinate.interface_forces(A), system.w, solver.RTOL)
    assert res <= 1e-14
    assert vertex.vertex_margins(A, system.h, system.w, x, solver.MARGIN_CAP) is not None
