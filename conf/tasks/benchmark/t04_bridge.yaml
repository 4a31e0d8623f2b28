# A low, wide barrier under the target: no straight column from the floor; span over it.
name: t04_bridge
targets: [[0.0, 2.0]]
obstacles:
  - {x: -0.9, z: 0.4, size: 0.8}
  - {x: 0.0, z: 0.4, size: 0.8}
  - {x: 0.9, z: 0.4, size: 0.8}
