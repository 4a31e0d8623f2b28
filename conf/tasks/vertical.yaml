# tasks=vertical: columns and towers only
kind: benchmark
names: [t01_column, t02_tower, t03_twin_columns, t05_ledge, t07_twin_towers, t10_wall]
files: []
transform: none     # none | mirror | shift+1 | shift-1: an exact variant of every task (bbrl/variants.py)
