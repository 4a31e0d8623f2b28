# A low target over a small obstacle: the block that reaches it cannot rest on the floor
# and is carried in compression by two neighbours.
name: t13_keystone
targets: [[0.0, 0.8]]
obstacles:
  - {x: 0.0, z: 0.2, size: 0.4}
