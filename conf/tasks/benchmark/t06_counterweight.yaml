# An overhanging target over a low barrier: the lever that reaches it tips about its column's
# edge unless a counterweight is placed on its back end first.
# Redesigned for robust physics: with squares only (and the target at [2.5, 2.5]) no plan could
# stand: squares on half-block offsets overhang their support by 0 or by 0.5, and 0.5 puts the
# centroid exactly over the edge. Trapezoids are allowed now and the target is lower: an
# inverted trapezoid on a column is the lever; the block that reaches the target sits on its
# front end, and without a second inverted trapezoid on the back end (placed before it, and
# leaned on by it) the lever's load lies exactly over the column's edge.
name: t06_counterweight
targets: [[2.5, 2.0]]
obstacles:
  - {x: 2.0, z: 0.45, size: 0.9}
  - {x: 2.9, z: 0.45, size: 0.9}
  - {x: 3.8, z: 0.45, size: 0.9}
shapes: [square, trapezoid]
