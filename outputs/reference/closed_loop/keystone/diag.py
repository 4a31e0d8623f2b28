import sys, dataclasses
import numpy as np
from bbrl.assembly import Assembly, Physics
from bbrl.config import physics_preset
from bbrl.search import ClosedLoopSnap, nearest_candidate
from bbrl.tasks import task_by_name, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS, World
from bbrl.certify import PAPER_NOISE
from bbrl import geometry as geo
task_name=sys.argv[1]; step=int(sys.argv[2]); draws=int(sys.argv[3])
task = task_by_name(task_name); plan = load_known_solutions()[task_name]
base = physics_preset("robust")
phys = Physics(actions=base.actions, contact=dataclasses.replace(base.contact, tol=0.03, angle_tol_deg=3.0))
snap = ClosedLoopSnap(task, phys, 0.25, 5.0)
key = plan[step]
for d in range(draws):
    w = World(DEFAULT_SETTINGS)
    for j, b in enumerate(plan[:step]):
        cmd = snap(w.blocks, b)
        w.place(cmd, PAPER_NOISE.apply(cmd, np.random.default_rng((0, d, j))))
    ok = snap(w.blocks, key) is not None
    # the keystone placed exactly where planned relative to drift: separation from every block
    polys = np.stack([bl.polygon for bl in w.blocks])
    sep = geo.separation(key.polygon[None], polys)[0]
    thetas = [round(bl.pose.theta - p.pose.theta, 2) for bl, p in zip(w.blocks, plan)]
    print(d, "snap" if ok else "NONE", "sep planned keystone vs blocks", np.round(sep, 3), "dtheta", thetas)
