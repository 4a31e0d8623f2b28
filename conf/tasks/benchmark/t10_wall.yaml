# Two targets at the same height, close together (several targets).
name: t10_wall
targets: [[-1.0, 2.5], [1.0, 2.5]]
