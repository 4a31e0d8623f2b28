"""Closed-loop noisy draws of every known solution under split observed-state tolerances
(contact distance tol, penetration, obstacle clearance): stands / no candidate / fell of N draws."""
import sys, time
import numpy as np
from bbrl.assembly import Physics
from bbrl.config import physics_preset
from bbrl.search import ClosedLoopSnap
from bbrl.tasks import load_known_solutions, benchmark
from bbrl.world import DEFAULT_SETTINGS, World
from bbrl.certify import PAPER_NOISE

settings = [tuple(float(v) for v in s.split("/")) for s in sys.argv[1].split(",")]
draws = int(sys.argv[2])
names = sys.argv[3].split(",") if len(sys.argv) > 3 else None
base = physics_preset("robust")
plans = load_known_solutions()
for task in benchmark():
    if names and task.name.split("_")[0] not in names:
        continue
    plan = plans[task.name]
    for tol, pen, clear in settings:
        phys = Physics(actions=base.actions, contact=base.contact.replace(tol=tol, penetration=pen, clearance=clear,
                                                                          angle_tol_deg=3.0))
        snap = ClosedLoopSnap(task, phys, 0.25, 5.0)
        stand, nos, fell = 0, 0, 0
        t0 = time.time()
        for d in range(draws):
            w = World(DEFAULT_SETTINGS); ok = True
            for j, b in enumerate(plan):
                cmd = snap(w.blocks, b)
                if cmd is None:
                    nos += 1; ok = False; break
                if w.place(cmd, PAPER_NOISE.apply(cmd, np.random.default_rng((0, d, j)))).collapsed:
                    fell += 1; ok = False; break
            stand += ok
        print(f"{task.name:20s} tol {tol:.2f} pen {pen:.2f} clear {clear:.2f}: stands {stand:2d}/{draws} "
              f"no candidate {nos:2d} fell {fell:2d}  {time.time()-t0:.0f}s", flush=True)
