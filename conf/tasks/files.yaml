# tasks=files tasks.files=[a.yaml,b.yaml]: arbitrary task files
kind: files
names: null
files: []
