# A higher target over a tall obstacle.
name: t12_high_arch
targets: [[0.0, 3.5]]
obstacles:
  - {x: 0.0, z: 0.9, size: 1.8}
