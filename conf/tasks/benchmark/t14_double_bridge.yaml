# Two targets, each over its own obstacle.
name: t14_double_bridge
targets: [[-2.5, 2.0], [2.5, 2.0]]
obstacles:
  - {x: -2.5, z: 0.6, size: 1.2}
  - {x: 2.5, z: 0.6, size: 1.2}
