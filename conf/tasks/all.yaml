# tasks=all: the 15 benchmark tasks of conf/tasks/benchmark/
kind: benchmark
names: null
files: []
transform: none     # none | mirror | shift+1 | shift-1: an exact variant of every task (bbrl/variants.py)
