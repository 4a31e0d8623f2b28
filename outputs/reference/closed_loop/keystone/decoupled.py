"""Closed-loop keystone draws with the tolerances decoupled (in-process patch, no file changed):
penetration of placed blocks PEN, obstacle clearance and space 0.03, stability contact distance GAP."""
import sys, dataclasses, time
import numpy as np
import bbrl.placements as pl
from bbrl.assembly import Physics
from bbrl.config import physics_preset
from bbrl.search import ClosedLoopSnap
from bbrl.tasks import task_by_name, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS, World
from bbrl.certify import PAPER_NOISE
orig = pl.valid_mask
CLEAR = 0.03
def run(task_name, pen, gap, draws=20):
    def patched(c, polygons, obstacles, tol=1e-9):
        return orig(c, polygons, obstacles[:0], pen) & orig(c, polygons[:0], obstacles, CLEAR)
    pl.valid_mask = patched
    task = task_by_name(task_name); plan = load_known_solutions()[task_name]
    base = physics_preset("robust")
    phys = Physics(actions=base.actions, contact=dataclasses.replace(base.contact, tol=gap, angle_tol_deg=3.0))
    snap = ClosedLoopSnap(task, phys, 0.25, 5.0)
    stand, nos, fell = 0, 0, 0
    for d in range(draws):
        w = World(DEFAULT_SETTINGS); ok = True
        for j, b in enumerate(plan):
            cmd = snap(w.blocks, b)
            if cmd is None: nos += 1; ok = False; break
            if w.place(cmd, PAPER_NOISE.apply(cmd, np.random.default_rng((0, d, j)))).collapsed: fell += 1; ok = False; break
        stand += ok
    pl.valid_mask = orig
    print(f"{task_name} penetration {pen} contact gap {gap} clearance {CLEAR}: stands {stand}/{draws}, no candidate {nos}, fell {fell}", flush=True)
for name in ("t04_bridge", "t09_arch"):
    for pen, gap in ((0.03, 0.03), (0.03, 0.1), (0.06, 0.1), (0.08, 0.12)):
        run(name, pen, gap)
