# A tall block under the target: span over its top.
name: t08_gate
targets: [[0.0, 3.0]]
obstacles:
  - {x: 0.0, z: 0.9, size: 1.8}
