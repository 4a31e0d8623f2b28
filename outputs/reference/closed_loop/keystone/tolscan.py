"""Observed-state contact tolerance vs the engine, on closed-loop noisy states of the 15 stored plans.

States: every prefix of 2 closed-loop noisy replays per plan (paper noise; snapped at tol 0.03).
For each state and tol: feasible candidates; each candidate in the union is placed in the engine
on the settled state exactly and with 2 noisy draws; fall rates per tol; dead ends per tol.
"""
import sys, dataclasses, time, json
import numpy as np
from bbrl.assembly import Assembly, Physics
from bbrl.config import physics_preset
from bbrl.search import ClosedLoopSnap
from bbrl.tasks import benchmark, load_known_solutions
from bbrl.world import DEFAULT_SETTINGS, World
from bbrl.certify import PAPER_NOISE
from bbrl import geometry as geo

tols = [0.03, 0.05, 0.08, 0.1]
draws, noisy_draws, cap = 2, 2, 30
base = physics_preset("robust")
phys = {t: Physics(actions=base.actions, contact=dataclasses.replace(base.contact, tol=t, angle_tol_deg=3.0)) for t in tols}
sols = load_known_solutions()
stats = {t: dict(states=0, dead=0, feas=0, ex_fall=0, nz_fall=0, nz_n=0, new=0, new_ex_fall=0, new_nz_fall=0, new_nz_n=0) for t in tols}
t0 = time.time()
rng0 = np.random.default_rng(7)
for task in benchmark():
    plan = sols[task.name]
    snap = ClosedLoopSnap(task, phys[0.03], 0.25, 5.0)
    for d in range(draws):
        w = World(DEFAULT_SETTINGS)
        states = [()]
        for j, b in enumerate(plan[:-1]):
            cmd = snap(w.blocks, b)
            if cmd is None: break
            if w.place(cmd, PAPER_NOISE.apply(cmd, np.random.default_rng((5, d, j)))).collapsed: break
            states.append(w.blocks)
        for s in states[1:]:
            a = Assembly(task, s)
            sets = {}
            for t in tols:
                c = a.feasible(phys[t]).candidates
                sets[t] = {(int(c.shape[i]), *np.round(c.pose[i], 6)): c.placement(i).block for i in range(len(c))}
            union = {}
            for t in tols: union.update(sets[t])
            keys = list(union)
            if len(keys) > cap:
                keys = [keys[i] for i in rng0.choice(len(keys), cap, replace=False)]
            res = {}
            for k in keys:
                blk = union[k]
                ww = World(DEFAULT_SETTINGS); ww.reset(s)
                ex = ww.place(blk).collapsed
                nz = []
                for r in range(noisy_draws):
                    ww = World(DEFAULT_SETTINGS); ww.reset(s)
                    nz.append(ww.place(blk, PAPER_NOISE.apply(blk, np.random.default_rng((9, r, hash(k) % 10**6)))).collapsed)
                res[k] = (ex, nz)
            for t in tols:
                st = stats[t]; st["states"] += 1; st["dead"] += len(sets[t]) == 0
                for k in keys:
                    if k not in sets[t]: continue
                    ex, nz = res[k]
                    st["feas"] += 1; st["ex_fall"] += ex; st["nz_fall"] += sum(nz); st["nz_n"] += len(nz)
                    if k not in sets[0.03]:
                        st["new"] += 1; st["new_ex_fall"] += ex; st["new_nz_fall"] += sum(nz); st["new_nz_n"] += len(nz)
    print(task.name, f"{time.time()-t0:.0f}s", flush=True)
for t in tols:
    st = stats[t]
    print(f"tol {t}: states {st['states']}, dead ends {st['dead']}, sampled feasible {st['feas']}, exact falls {st['ex_fall']} "
          f"({st['ex_fall']/max(st['feas'],1):.3f}), noisy falls {st['nz_fall']}/{st['nz_n']} ({st['nz_fall']/max(st['nz_n'],1):.3f}); "
          f"not feasible at 0.03: {st['new']}, exact falls {st['new_ex_fall']}, noisy {st['new_nz_fall']}/{st['new_nz_n']}")
json.dump(stats, open("/tmp/helper12/tolscan.json", "w"), indent=1)
