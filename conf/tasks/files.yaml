# tasks=files tasks.files=[a.yaml,b.yaml]: arbitrary task files
kind: files
names: null
files: []
transform: none     # none | mirror | shift+1 | shift-1: an exact variant of every task (bbrl/variants.py)
