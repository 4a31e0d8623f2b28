# Climb beside a large block to a point above its far side.
name: t05_ledge
targets: [[1.0, 3.5]]
obstacles:
  - {x: -1.0, z: 1.0, size: 2.0}
