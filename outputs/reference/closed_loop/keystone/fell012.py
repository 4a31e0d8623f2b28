import dataclasses, numpy as np
from bbrl.assembly import Physics
from bbrl.config import physics_preset
from bbrl.search import ClosedLoopSnap
from bbrl.tasks import task_by_name, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS, World
from bbrl.certify import PAPER_NOISE
from bbrl import geometry as geo
task = task_by_name("t04_bridge"); plan = load_known_solutions()["t04_bridge"]
base = physics_preset("robust")
phys = Physics(actions=base.actions, contact=dataclasses.replace(base.contact, tol=0.12, angle_tol_deg=3.0))
snap = ClosedLoopSnap(task, phys, 0.25, 5.0)
for d in range(20):
    w = World(DEFAULT_SETTINGS)
    for j, b in enumerate(plan):
        cmd = snap(w.blocks, b)
        if cmd is None: break
        before = w.blocks
        s = w.place(cmd, PAPER_NOISE.apply(cmd, np.random.default_rng((0, d, j))))
        if s.collapsed:
            sep = geo.separation(cmd.polygon[None], np.stack([x.polygon for x in before]))[0]
            print(d, "step", j, "fallen", s.fallen, "moved", np.round(s.moved, 3), "cmd sep", np.round(sep, 3))
            break
