# Two independent columns of different heights (several targets).
name: t03_twin_columns
targets: [[-2.5, 2.0], [2.5, 3.0]]
