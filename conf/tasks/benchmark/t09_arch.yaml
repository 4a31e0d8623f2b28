# A barrier 3.5 blocks wide under the target: too wide for a one-sided cantilever.
name: t09_arch
targets: [[0.0, 2.0]]
obstacles:
  - {x: -1.4, z: 0.35, size: 0.7}
  - {x: -0.7, z: 0.35, size: 0.7}
  - {x: 0.0, z: 0.35, size: 0.7}
  - {x: 0.7, z: 0.35, size: 0.7}
  - {x: 1.4, z: 0.35, size: 0.7}
