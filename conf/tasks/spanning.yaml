# tasks=spanning: targets above obstacles (spans, cantilevers, arches) and the counterweight task
kind: benchmark
names: [t04_bridge, t06_counterweight, t08_gate, t09_arch, t12_high_arch, t13_keystone, t14_double_bridge, t15_aqueduct]
files: []
transform: none     # none | mirror | shift+1 | shift-1: an exact variant of every task (bbrl/variants.py)
