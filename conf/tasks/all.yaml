# tasks=all: the 15 benchmark tasks of conf/tasks/benchmark/
kind: benchmark
names: null
files: []
