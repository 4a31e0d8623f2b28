"""Geometry: shapes, poses, predicates — checked against hand values and shapely."""

import math

import numpy as np
import pytest
import shapely

from bbrl import geometry as geo
from bbrl.geometry import Block, Pose


def test_square_is_unit_and_centred():
    v = geo.SHAPES["square"].vertices
    assert np.allclose(v, [[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    assert geo.polygon_area(v) == pytest.approx(1.0)


def test_trapezoid_is_half_a_regular_hexagon_of_side_one():
    v = geo.SHAPES["trapezoid"].vertices
    f = geo.faces(v[None])
    assert f.length[0] == pytest.approx([2.0, 1.0, 1.0, 1.0])  # long base, leg, short base, leg
    height = v[:, 1].max() - v[:, 1].min()
    assert height == pytest.approx(math.sqrt(3) / 2)
    # legs at 60 degrees to the long base
    leg = v[2] - v[1]
    assert math.degrees(math.atan2(leg[1], leg[0])) == pytest.approx(120.0)
    assert geo.polygon_area(v) == pytest.approx(3 * math.sqrt(3) / 4)  # half of 6 * (sqrt3/4)
    assert np.allclose(geo.polygon_centroid(v), 0.0, atol=1e-12)


def test_pose_places_centroid_and_rotates_counter_clockwise():
    b = Block("square", Pose(1.0, 2.0, 90.0))
    poly = b.polygon
    assert np.allclose(geo.polygon_centroid(poly), [1.0, 2.0])
    # vertex 0 (-0.5, -0.5) rotated by +90 degrees goes to (0.5, -0.5)
    assert np.allclose(poly[0], [1.5, 1.5])
    assert geo.polygon_area(poly) > 0  # still counter-clockwise


def test_unknown_shape_is_rejected_with_its_name():
    with pytest.raises(ValueError, match="hexagon"):
        Block("hexagon", Pose(0, 0))


def test_face_normals_point_outward():
    poly = Block("trapezoid", Pose(0, 0, 0)).polygon
    f = geo.faces(poly[None])
    c = geo.polygon_centroid(poly)
    outward = np.einsum("vd,vd->v", f.normal[0], f.midpoint[0] - c)
    assert (outward > 0).all()
    assert np.allclose(f.normal[0, 0], [0, -1])  # long base faces down


def test_separation_of_touching_squares_is_zero_and_overlap_is_penetration():
    a = Block("square", Pose(0, 0.5)).polygon[None]
    touching = Block("square", Pose(1.0, 0.5)).polygon[None]
    overlapping = Block("square", Pose(0.8, 0.5)).polygon[None]
    apart = Block("square", Pose(1.3, 0.5)).polygon[None]
    assert geo.separation(a, touching)[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert geo.separation(a, overlapping)[0, 0] == pytest.approx(-0.2)
    assert geo.separation(a, apart)[0, 0] == pytest.approx(0.3)
    assert not geo.overlaps(a, touching)[0, 0]
    assert geo.touches_or_overlaps(a, touching)[0, 0]


def test_overlap_predicate_agrees_with_shapely_on_random_pairs():
    rng = np.random.default_rng(0)
    n = 400
    shapes = rng.choice(geo.SHAPE_NAMES, size=(n, 2))
    poses = rng.uniform([-1.5, -1.5, 0], [1.5, 1.5, 360], size=(n, 2, 3))
    a = np.stack([Block(s, Pose(*p)).polygon for s, p in zip(shapes[:, 0], poses[:, 0], strict=True)])
    b = np.stack([Block(s, Pose(*p)).polygon for s, p in zip(shapes[:, 1], poses[:, 1], strict=True)])
    sep = geo.separation(a, b).diagonal()
    areas = shapely.area(shapely.intersection(shapely.polygons(a), shapely.polygons(b)))
    dist = shapely.distance(shapely.polygons(a), shapely.polygons(b))
    decided = np.abs(sep) > 1e-6
    assert ((sep < 0) == (areas > 1e-9))[decided].all()
    # when apart, the separating-axis gap is a lower bound on the true distance
    apart = sep > 1e-6
    assert (sep[apart] <= dist[apart] + 1e-9).all()


def test_target_on_the_boundary_counts_as_inside():
    poly = Block("square", Pose(0, 0.5)).polygon[None]
    pts = np.array([[0.5, 1.0], [0.0, 0.5], [0.5001, 0.5]])
    assert geo.contains_points(poly, pts)[0].tolist() == [True, True, False]


def test_inside_space_allows_touching_walls_and_floor():
    ok = Block("square", Pose(-4.5, 0.5)).polygon[None]
    out = Block("square", Pose(-4.6, 0.5)).polygon[None]
    below = Block("square", Pose(0, 0.4)).polygon[None]
    assert geo.inside_space(ok)[0]
    assert not geo.inside_space(out)[0]
    assert not geo.inside_space(below)[0]


def test_interfaces_of_a_square_on_a_square_and_on_the_floor():
    polys = np.stack([Block("square", Pose(0, 0.5)).polygon, Block("square", Pose(0.3, 1.5)).polygon])
    ifs = geo.interfaces(polys)
    assert sorted(zip(ifs.a.tolist(), ifs.b.tolist(), strict=True)) == [(-1, 0), (0, 1)]
    k = int(np.nonzero(ifs.a == 0)[0][0])
    seg = sorted([ifs.p0[k, 0], ifs.p1[k, 0]])
    assert seg == pytest.approx([-0.2, 0.5])  # overlap of [-0.5, 0.5] and [-0.2, 0.8]
    assert ifs.normal[k] == pytest.approx([0.0, 1.0])


def test_side_by_side_blocks_touch_along_their_shared_face():
    polys = np.stack([Block("square", Pose(0, 0.5)).polygon, Block("square", Pose(1.0, 0.5)).polygon])
    ifs = geo.interfaces(polys)
    k = int(np.nonzero(ifs.a == 0)[0][0])
    assert ifs.normal[k] == pytest.approx([1.0, 0.0])
    assert sorted([ifs.p0[k, 1], ifs.p1[k, 1]]) == pytest.approx([0.0, 1.0])


def test_corner_contact_is_not_an_interface():
    polys = np.stack([Block("square", Pose(0, 0.5)).polygon, Block("square", Pose(1.0, 1.5)).polygon])
    ifs = geo.interfaces(polys)
    assert not ((ifs.a == 0) & (ifs.b == 1)).any()


def test_canonical_key_ignores_vertex_order_and_square_symmetry():
    a = Block("square", Pose(0.25, 1.5, 0.0))
    b = Block("square", Pose(0.25, 1.5, 90.0))
    c = Block("trapezoid", Pose(0.25, 1.5, 0.0))
    d = Block("trapezoid", Pose(0.25, 1.5, 180.0))
    assert geo.canonical_key(a.shape, a.polygon) == geo.canonical_key(b.shape, b.polygon)
    assert geo.canonical_key(c.shape, c.polygon) != geo.canonical_key(d.shape, d.polygon)


def random_blocks(rng, n, spread=3.0):
    shapes = rng.choice(geo.SHAPE_NAMES, n)
    return np.stack([Block(s, Pose(*rng.uniform(-spread, spread, 2), rng.uniform(0, 360))).polygon for s in shapes])


def test_paired_and_thresholded_separation_equal_the_full_table():
    rng = np.random.default_rng(0)
    a, b = random_blocks(rng, 60), random_blocks(rng, 40)
    full = geo.separation(a, b)
    i, j = np.nonzero(np.ones(full.shape, bool))
    np.testing.assert_array_equal(geo.paired_separation(a[i], b[j]), full[i, j])
    for threshold in (-0.1, 0.0, 0.2):
        np.testing.assert_array_equal(
            geo.separation_exceeds(a, b, i, j, threshold, strict=True), full[i, j] > threshold
        )
        np.testing.assert_array_equal(
            geo.separation_exceeds(a, b, i, j, threshold, strict=False), full[i, j] >= threshold
        )


def test_separation_is_at_least_the_bound_times_the_box_gap():
    # The box-gap shortcut of the validity test rests on this bound (cos of half the largest exterior angle).
    rng = np.random.default_rng(1)
    a, b = random_blocks(rng, 200, 4.0), random_blocks(rng, 200, 4.0)
    gap = geo.box_gaps(geo.bounding_boxes(a), geo.bounding_boxes(b))
    sep = geo.separation(a, b)
    bound = geo.separation_bound(a)
    assert bound == pytest.approx(0.5, rel=1e-6)  # trapezoids: exterior angles up to 120 degrees
    apart = gap > 0
    assert apart.sum() > 1000 and (sep[apart] >= bound * gap[apart] - 1e-12).all()
    assert (sep[apart] < 0.99 * gap[apart]).any()  # the bound is needed: box gaps overstate the separation


def test_block_interfaces_with_the_box_filter_equal_those_of_every_pair():
    rng = np.random.default_rng(2)
    for _ in range(20):
        # squares on a half-unit lattice (many flush faces), a few slightly off
        xs, zs = rng.integers(-6, 7, 25) * 0.5, rng.integers(1, 8, 25) * 0.5
        polys = np.stack([Block("square", Pose(x, z, 0.0)).polygon for x, z in zip(xs, zs, strict=True)])
        polys += rng.normal(0, 2e-4, (len(polys), 1, 2)) * (rng.random((len(polys), 1, 1)) < 0.3)
        idx = np.arange(len(polys))
        for tol in (1e-6, 1e-3):
            fast = geo.block_interfaces(polys, idx, polys, idx, tol, 1.0, upper_only=True)
            i, j = np.nonzero(idx[:, None] < idx[None, :])
            every = geo.block_interfaces(polys, idx, polys, idx, tol, 1.0, upper_only=True, pairs=(i, j))
            for field in ("a", "b", "p0", "p1", "normal"):
                np.testing.assert_array_equal(getattr(fast, field), getattr(every, field))


def test_point_polygon_distance_is_zero_inside_and_the_euclidean_gap_outside():
    from bbrl.geometry import point_polygon_distance

    square = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    triangle = np.array([[[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]])
    points = np.array([[0.5, 0.5], [2.0, 0.5], [2.0, 2.0], [1.0, 0.5], [-0.5, -0.5]])
    d = np.concatenate([point_polygon_distance(points, square), point_polygon_distance(points, triangle)])
    # by hand: inside, 1 to the right, sqrt(2) from the corner (1, 1), on the edge, sqrt(0.5) from the origin
    assert np.allclose(d[0], [0.0, 1.0, np.sqrt(2.0), 0.0, np.sqrt(0.5)])
    # the triangle x + z <= 2: (2, 2) is sqrt(2) from its hypotenuse, (2, 0.5) is 0.5 / sqrt(2) from it
    assert np.allclose(d[1], [0.0, 0.5 / np.sqrt(2.0), np.sqrt(2.0), 0.0, np.sqrt(0.5)])
