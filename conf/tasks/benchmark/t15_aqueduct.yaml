# Two targets over one long low barrier: a bridge with a block carried between two cantilevers.
name: t15_aqueduct
targets: [[-1.0, 2.0], [1.0, 2.0]]
obstacles:
  - {x: -1.8, z: 0.4, size: 0.8}
  - {x: -0.9, z: 0.4, size: 0.8}
  - {x: 0.0, z: 0.4, size: 0.8}
  - {x: 0.9, z: 0.4, size: 0.8}
  - {x: 1.8, z: 0.4, size: 0.8}
