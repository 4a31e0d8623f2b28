# A single column: reach a point 2.5 blocks above the floor.
name: t01_column
targets: [[0.0, 2.5]]
