# An overhanging target over a low barrier, squares only: the cantilever that reaches it
# tips unless a counterweight is placed on its back end first.
name: t06_counterweight
targets: [[2.5, 2.5]]
obstacles:
  - {x: 2.0, z: 0.45, size: 0.9}
  - {x: 2.9, z: 0.45, size: 0.9}
  - {x: 3.8, z: 0.45, size: 0.9}
shapes: [square]
