# Two targets, each over its own obstacle: two bridges.
# Redesigned for robust physics with a 12-block budget (was 10): the plain-RBE 10-block plans
# relied on knife edges. The engine-checked beam planner has since found a 10-block plan that
# stands at every step (known_solutions.json); the budget keeps its +2 margin.
name: t14_double_bridge
targets: [[-2.5, 2.0], [2.5, 2.0]]
obstacles:
  - {x: -2.5, z: 0.6, size: 1.2}
  - {x: 2.5, z: 0.6, size: 1.2}
max_blocks: 12
