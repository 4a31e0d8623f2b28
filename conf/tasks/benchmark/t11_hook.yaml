# One low target and one high target over an obstacle.
name: t11_hook
targets: [[2.0, 3.0], [-2.0, 1.0]]
obstacles:
  - {x: 2.0, z: 1.0, size: 1.0}
