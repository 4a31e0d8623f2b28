"""Closed-loop noisy draws of a plan at several observed-state tolerances: per draw, where it ends."""
import sys, time, dataclasses
import numpy as np
from bbrl.assembly import Assembly, Physics
from bbrl.config import physics_preset
from bbrl.search import ClosedLoopSnap, nearest_candidate
from bbrl.tasks import task_by_name, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS, World
from bbrl.certify import PAPER_NOISE

task_name = sys.argv[1]
tols = [float(t) for t in sys.argv[2].split(",")]
draws = int(sys.argv[3]) if len(sys.argv) > 3 else 20
task = task_by_name(task_name)
plan = load_known_solutions()[task_name]
base = physics_preset("robust")
for tol in tols:
    contact = dataclasses.replace(base.contact, tol=tol, angle_tol_deg=3.0)
    phys = Physics(actions=base.actions, contact=contact)
    snap = ClosedLoopSnap(task, phys, 0.25, 5.0)
    res = {"stand": 0, "nosnap": [], "fell": [], "offgoal": 0}
    t0 = time.time()
    for d in range(draws):
        w = World(DEFAULT_SETTINGS)
        ok = True
        for j, b in enumerate(plan):
            cmd = snap(w.blocks, b)
            if cmd is None:
                res["nosnap"].append(j); ok = False; break
            noisy = PAPER_NOISE.apply(cmd, np.random.default_rng((0, d, j)))
            s = w.place(cmd, noisy)
            if s.collapsed:
                res["fell"].append(j); ok = False; break
        if ok:
            res["stand"] += 1
            if not Assembly(task, w.blocks).solved():
                res["offgoal"] += 1
    print(f"{task_name} tol={tol}: stands {res['stand']}/{draws} (of which not solved {res['offgoal']}), "
          f"no candidate at steps {res['nosnap']}, fell at steps {res['fell']}  {time.time()-t0:.1f}s", flush=True)
