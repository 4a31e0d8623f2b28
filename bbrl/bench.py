"""Benchmark scripts (not tests): ``python -m bbrl.bench stability`` and friends.

Every comparison is measured side by side in one run on the same inputs, because these
machines are shared and noisy; report ratios, not absolute times from different runs.
"""

from __future__ import annotations

import argparse
import importlib
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from bbrl import geometry as geo
from bbrl import reference, stability
from bbrl.assembly import Assembly, Physics
from bbrl.geometry import Block, Pose
from bbrl.placements import enumerate_candidates, valid_mask
from bbrl.tasks import benchmark, load_known_solutions


def _median_time(fn: Callable[[], object], repeat: int = 1) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def solution_states() -> list[Assembly]:
    """Every prefix (empty included) of every benchmark task's known solution."""
    sols = load_known_solutions()
    out = []
    for task in benchmark():
        blocks = sols[task.name]
        out += [Assembly(task, tuple(blocks[:k])) for k in range(len(blocks) + 1)]
    return out


def candidate_assemblies(states: list[Assembly]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(state polygons, candidate polygon) for every valid candidate placement of every state."""
    out = []
    for s in states:
        polys = s.polygons
        c = enumerate_candidates(polys, s.task.shapes)
        ok = valid_mask(c, polys, s.task.obstacle_polygons)
        out += [(polys, p) for p in c.polygon[ok]]
    return out


def random_states(n_blocks: tuple[int, ...], per_count: int, seed: int, physics: Physics) -> dict[int, list[Assembly]]:
    """States with exactly ``n`` blocks from seeded random feasible rollouts on the benchmark tasks."""
    rng = np.random.default_rng(seed)
    tasks = benchmark()
    want = max(n_blocks)
    found: dict[int, list[Assembly]] = {n: [] for n in n_blocks}
    tries = 0
    while min(len(v) for v in found.values()) < per_count and tries < 50 * per_count:
        tries += 1
        a = Assembly(tasks[int(rng.integers(len(tasks)))])
        for _ in range(want + 1):
            if len(a) in found and len(found[len(a)]) < per_count:
                found[len(a)].append(a)
            if len(a) == want:
                break
            fs = a.feasible(physics)
            if len(fs) == 0:
                break
            a = a.add(fs.candidates.placement(int(rng.integers(len(fs)))).block)
    return found


def _rect(x0: float, z0: float, w: float, h: float) -> np.ndarray:
    return np.array([[x0, z0], [x0 + w, z0], [x0 + w, z0 + h], [x0, z0 + h]])


def _harmonic(n: int) -> list[np.ndarray]:
    """Unit squares stacked, block k from the top overhanging the one below by 0.9 / (2k)."""
    xs = [0.0]
    for k in range(n - 1, 0, -1):
        xs.append(xs[-1] + 0.9 / (2 * k))
    return [_rect(x - 0.5, float(i), 1.0, 1.0) for i, x in enumerate(xs)]


def _trapezoids(n: int) -> list[np.ndarray]:
    """Upright and inverted trapezoids alternating, each flush on the one below, shifted by ±0.1."""
    h = geo.TRAPEZOID_HEIGHT
    out = []
    for i in range(n):
        upright = i % 2 == 0
        theta = 0.0 if upright else 180.0
        dz = 4 * h / 9 if upright else 5 * h / 9  # the centroid above the base it stands on
        out.append(Block("trapezoid", Pose(0.1 * (-1) ** (i // 2), i * h + dz, theta)).polygon)
    return out


def _cantilever(n: int) -> list[np.ndarray]:
    """A column of squares, a 3-long plank overhanging it, and counterweights stacked on the plank's back end."""
    column = max(1, (n - 1) // 2)
    out = [_rect(-0.5, float(i), 1.0, 1.0) for i in range(min(column, n - 1))]
    z = float(len(out))
    out.append(_rect(-0.9, z, 3.0, 0.5))
    out += [_rect(-0.9, z + 0.5 + i, 1.0, 1.0) for i in range(n - len(out))]
    return out


def _arch(n: int) -> list[np.ndarray]:
    """Two corbelled piers (each course 0.2 further in) carrying a lintel; an odd block stands on the lintel."""
    k = (n - 1) // 2
    out = []
    for i in range(k):
        out += [_rect(-2.5 + 0.2 * i, float(i), 1.0, 1.0), _rect(1.5 - 0.2 * i, float(i), 1.0, 1.0)]
    span = 4.0 - 0.4 * (k - 1)
    out.append(_rect(-span / 2 - 0.5, float(k), span + 1.0, 0.5))
    if n % 2 == 0:
        out.append(_rect(-0.5, k + 0.5, 1.0, 1.0))
    return out


def check_assemblies(max_blocks: int = 15) -> dict[int, list[tuple[str, list[np.ndarray]]]]:
    """Assemblies of 1..max_blocks blocks by size: harmonic stacks, trapezoid stacks, cantilevers, arches."""
    families = {"harmonic": (_harmonic, 1), "trapezoids": (_trapezoids, 1), "cantilever": (_cantilever, 2),
                "arch": (_arch, 3)}  # fmt: skip
    return {n: [(name, make(n)) for name, (make, least) in families.items() if n >= least]
            for n in range(1, max_blocks + 1)}  # fmt: skip


def load_revision(rev: str) -> ModuleType:
    """The ``bbrl`` package of git revision ``rev``, importable beside this one as ``bbrl_before``.

    For side-by-side timings of an older implementation in the same process: the revision's
    ``bbrl/`` is extracted to a temporary directory and its own imports of ``bbrl`` renamed.
    """
    root = Path(tempfile.mkdtemp(prefix="bbrl_before_"))
    repo = Path(__file__).resolve().parent.parent
    tar = subprocess.run(["git", "archive", "--format=tar", rev, "bbrl"], cwd=repo, check=True, capture_output=True)
    subprocess.run(["tar", "-x", "-C", str(root)], input=tar.stdout, check=True)
    (root / "bbrl").rename(root / "bbrl_before")
    for f in (root / "bbrl_before").rglob("*.py"):
        f.write_text(re.sub(r"\bbbrl\b", "bbrl_before", f.read_text()))
    sys.path.insert(0, str(root))
    return importlib.import_module("bbrl_before")


def _implementations(before: ModuleType | None) -> list[tuple[str, ModuleType]]:
    if before is None:
        return [("", importlib.import_module("bbrl"))]
    for name in ("stability", "placements"):
        importlib.import_module(f"{before.__name__}.{name}")
    return [("before", before), ("after", importlib.import_module("bbrl"))]


def _interleaved(fns: list[Callable[[], object]], repeat: int) -> list[float]:
    """Median time of each function, their calls interleaved (alternating order) so that load hits all alike."""
    times: list[list[float]] = [[] for _ in fns]
    for r in range(repeat):
        order = range(len(fns)) if r % 2 == 0 else reversed(range(len(fns)))
        for k in order:
            t0 = time.perf_counter()
            fns[k]()
            times[k].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def bench_check_by_size(repeat: int, max_blocks: int = 15, before: ModuleType | None = None) -> None:
    """``stability.check`` with and without the margin, beside the cvxpy formulation, by assembly size.

    With ``before`` (:func:`load_revision`), that implementation is timed too, interleaved.
    """
    impls = _implementations(before)
    print(f"stability.check on harmonic stacks, trapezoid stacks, cantilevers and arches (medians over the families "
          f"of each size; each timing the median of {repeat} interleaved calls)")  # fmt: skip
    cols = [f"{tag} {kind}".strip() for kind in ("margin=False", "margin=True") for tag, _ in impls]
    print(f"{'blocks':>6s} {'n':>2s} " + " ".join(f"{c + ' ms':>21s}" for c in cols) + f" {'cvxpy ms':>9s}")
    rows = []
    for n, assemblies in check_assemblies(max_blocks).items():
        per = []
        for _, polys in assemblies:
            lists = [p.tolist() for p in polys]
            fns = [
                lambda m=m, mod=mod, ls=lists: mod.stability.check(ls, margin=m)
                for m in (False, True)
                for _, mod in impls
            ]
            per.append([*_interleaved(fns, repeat), _median_time(lambda p=polys: reference.is_stable(p), 3)])
        rows.append(np.median(np.array(per) * 1e3, 0))
        print(f"{n:6d} {len(assemblies):2d} " + " ".join(f"{v:21.3f}" for v in rows[-1][:-1]) + f" {rows[-1][-1]:9.2f}")
    allm = np.median(np.array(rows), 0)
    print(f"{'all':>6s} {'':2s} " + " ".join(f"{v:21.3f}" for v in allm[:-1]) + f" {allm[-1]:9.2f}")


def bench_stability(samples: int, seed: int, before: str | None = None) -> None:
    physics = Physics()
    states = solution_states()
    pairs = candidate_assemblies(states)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(pairs), size=min(samples, len(pairs)), replace=False)
    chosen = [pairs[i] for i in sorted(pick)]
    print(f"states: {len(states)} prefixes of the 15 known solutions; {len(pairs)} (state, valid candidate) "
          f"assemblies, {len(chosen)} sampled (seed {seed})")  # fmt: skip

    t_check, t_ctx, t_margin, t_cvx = [], [], [], []
    agree = 0
    for polys, cand in chosen:
        full = [*polys, cand]
        t0 = time.perf_counter()
        ours = stability.check(full, physics.contact, margin=False).stable
        t_check.append(time.perf_counter() - t0)
        ctx = stability.StabilityContext(polys, physics.contact)
        t0 = time.perf_counter()
        ctx.check_candidate(cand)
        t_ctx.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        stability.check(full, physics.contact, margin=True)
        t_margin.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = reference.is_stable(full, physics.contact.mu)
        t_cvx.append(time.perf_counter() - t0)
        agree += ours == ref
    med = {k: statistics.median(v) * 1e3 for k, v in
           [("check", t_check), ("ctx", t_ctx), ("margin", t_margin), ("cvxpy", t_cvx)]}  # fmt: skip
    print(f"\nstability check, median over {len(chosen)} assemblies (agreement with cvxpy: {agree}/{len(chosen)})")
    print(f"{'implementation':52s} {'median ms':>10s} {'cvxpy / this':>13s}")
    rows = [
        ("cvxpy, rebuilt per check (reference.is_stable)", med["cvxpy"]),
        ("bbrl.stability.check(margin=False): validate+assemble+solve", med["check"]),
        ("StabilityContext.check_candidate (feasible-set path)", med["ctx"]),
        ("bbrl.stability.check(margin=True): + margin LP (pivots)", med["margin"]),
    ]
    for name, ms in rows:
        print(f"{name:52s} {ms:10.3f} {med['cvxpy'] / ms:12.1f}x")

    old = load_revision(before) if before else None
    print()
    bench_check_by_size(repeat=101, before=old)  # medians of many calls: the machines are shared
    print()
    bench_feasible(seed, before=old)


#: The contact models of the feasible-set benchmark: the paper's RBE and a robust one with a minimum margin.
FEASIBLE_CONTACTS: dict[str, dict[str, float]] = {
    "rbe": {},
    "min_margin=0.05": {"tol": 1e-3, "angle_tol_deg": 1.0, "min_margin": 0.05},
}


def bench_feasible(seed: int, per_count: int = 30, repeat: int = 3, before: ModuleType | None = None) -> None:
    """The full feasible set (enumeration, validity, every stability check) at 0/5/10 blocks, per contact model.

    States come from seeded random feasible rollouts on the benchmark under the same contact
    model; each timing is the median of ``repeat`` calls on a state (interleaved with the
    ``before`` implementation, if given).
    """
    impls = _implementations(before)
    print("full feasible set (enumeration + validity + all stability checks), random rollouts on the benchmark")
    heads = " ".join(f"{(tag + ' median ms').strip():>17s} {(tag + ' p90').strip():>10s}" for tag, _ in impls)
    print(f"{'contact':>16s} {'blocks':>6s} {'states':>6s} {heads} {'feasible':>9s}")
    for name, fields in FEASIBLE_CONTACTS.items():
        physics = Physics(contact=stability.ContactModel(**fields))
        models = [(mod, mod.stability.ContactModel(**fields)) for _, mod in impls]
        for n, sts in random_states((0, 5, 10), per_count=per_count, seed=seed, physics=physics).items():
            t = np.array([_interleaved([lambda s=s, mod=mod, c=c: mod.placements.feasible_placements(
                s.polygons, s.task.shapes, s.task.obstacle_polygons, mod.placements.ActionSet(), c)
                for mod, c in models], repeat) for s in sts]) * 1e3  # fmt: skip
            cells = " ".join(f"{np.median(x):17.2f} {np.percentile(x, 90):10.2f}" for x in t.T)
            sizes = [len(s.feasible(physics)) for s in sts]
            print(f"{name:>16s} {n:6d} {len(sts):6d} {cells} {np.median(sizes):9.0f}")


def bench_env(episodes_per_task: int, seed: int) -> None:
    """Random-policy env throughput; step latency by the number of blocks of the state it computes."""
    import torch
    from tensordict import TensorDict

    from bbrl.env import AssemblyEnv
    from bbrl.planners import RandomPolicy

    tasks = benchmark()
    env = AssemblyEnv(tasks, seed=seed)
    policy = RandomPolicy(seed)
    lat: dict[int, list[tuple[float, float, float, float]]] = {}
    n_steps, t_all = 0, 0.0
    for _ in range(episodes_per_task):
        for ti in range(len(tasks)):
            t0 = time.perf_counter()
            td = env.reset(TensorDict({"task_index": torch.tensor([ti])}, batch_size=[]))
            dt = time.perf_counter() - t0
            t_all += dt
            tm = env.last_timing
            lat.setdefault(0, []).append((dt, tm["feasible_s"], tm["render_s"], tm["observe_s"]))
            while True:
                td = policy(td)
                t0 = time.perf_counter()
                td = env.step(td)
                dt = time.perf_counter() - t0
                t_all += dt
                n_steps += 1
                tm = env.last_timing
                lat.setdefault(len(env.assembly), []).append((dt, tm["feasible_s"], tm["render_s"], tm["observe_s"]))
                if bool(td["next", "done"]):
                    break
                td = env.step_mdp(td)
    print(f"random policy, {episodes_per_task} episode(s) per task on the 15 tasks: {n_steps} steps, "
          f"{n_steps / t_all:.1f} env steps/s (env time only)")  # fmt: skip
    print(f"{'blocks':>6s} {'n':>5s} {'step ms':>8s} {'feasible':>9s} {'render':>7s} {'tensors':>8s}   (medians)")
    for n in sorted(lat):
        a = np.array(lat[n]) * 1e3
        label = f"{n}" + (" (reset)" if n == 0 else "")
        print(f"{label:>6s} {len(a):5d} {np.median(a[:, 0]):8.2f} {np.median(a[:, 1]):9.2f} "
              f"{np.median(a[:, 2]):7.2f} {np.median(a[:, 3]):8.2f}")  # fmt: skip


#: The encoder widths ``bench policy`` times unless ``--widths`` names others.
POLICY_WIDTHS = ((8, 16, 32, 64), (8, 16, 32), (16, 32, 64))


def bench_policy(repeats: int, widths_list: tuple[tuple[int, ...], ...] = POLICY_WIDTHS) -> None:
    """U-Net cost: inference per candidate and one Adam step (B = 32), for widths and precisions."""
    import torch
    from tensordict import TensorDict
    from torchrl.objectives import HardUpdate

    from bbrl.loss import SuccessorFeatureLoss
    from bbrl.nets import SuccessorFeatures, native_bf16, stack_inputs
    from bbrl.tracking import cpu_model

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {cpu_model()}, native bf16: {native_bf16()}")
    print(f"{'widths':>16s} {'precision':>10s} {'ms/candidate':>13s} {'module path':>12s} {'ms/Adam step (B=32)':>20s}")
    g = torch.Generator().manual_seed(0)
    for widths in widths_list:
        for bf16 in (True, False):
            net = SuccessorFeatures(widths, bf16=bf16)
            x = torch.rand(128, 64, 64, generator=g)
            a = torch.rand(128, 64, 64, generator=g) > 0.9
            t = torch.rand(128, 2, 64, 64, generator=g)
            with torch.no_grad():  # no autograd: the fused path (bbrl.nets.fused_unet), in either precision
                net(x, a, t)
                inf = _median_time(lambda net=net, x=x, a=a, t=t: net(x, a, t), repeats) / 128

                # the module path (one kernel per layer and per activation), for the fused path's ratio
                def layers(net=net, x=x, a=a, t=t, bf16=bf16):
                    inp = stack_inputs(x, a, t).contiguous(memory_format=torch.channels_last)
                    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                        return net.unet(inp).float() + net.phi(a, None, t)

                module = _median_time(layers, repeats) / 128
            loss = SuccessorFeatureLoss(net)
            HardUpdate(loss, value_network_update_interval=1)  # as in training (never stepped: timing only)
            opt = torch.optim.Adam(loss.parameters(), 5e-4)
            batch = {"state": x[:32], "action_image": a[:32], "task": t[:32], "next_state": x[:32],
                     "next_action_image": a[32:64], "terminal": torch.zeros(32, dtype=torch.bool)}  # fmt: skip
            b = TensorDict(batch, [32])

            def step(loss=loss, opt=opt, b=b):
                out = loss(b)
                opt.zero_grad()
                out["loss_sf"].backward()
                opt.step()

            step()
            tr = _median_time(step, repeats)
            name = "bf16+CL" if bf16 else "fp32"
            print(f"{'-'.join(map(str, widths)):>16s} {name:>10s} {inf * 1e3:13.3f} {module * 1e3:12.3f} "
                  f"{tr * 1e3:20.1f}")  # fmt: skip


def _widths(text: str) -> tuple[int, ...]:
    """``--widths 16-32-64-128``: positive integers joined by dashes, at least two levels."""
    try:
        widths = tuple(int(w) for w in text.split("-"))
    except ValueError:
        widths = ()
    if len(widths) < 2 or min(widths) <= 0:
        raise argparse.ArgumentTypeError(f"widths must be two or more positive integers joined by '-', got {text!r}")
    return widths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    s = sub.add_parser("stability", help="stability check vs cvxpy (sampled, and by assembly size); feasible-set time")
    s.add_argument("--samples", type=int, default=400)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--before", metavar="REV", help="also time the implementation of git revision REV, interleaved")
    e = sub.add_parser("env", help="env steps/s with the random policy; step latency at 0..10 blocks")
    e.add_argument("--episodes", type=int, default=4, help="episodes per task")
    e.add_argument("--seed", type=int, default=0)
    p = sub.add_parser("policy", help="U-Net inference per candidate and Adam step time")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--widths",
        nargs="+",
        type=_widths,
        metavar="W-W-…",
        help="encoder widths to time, e.g. 8-16-32-64 16-32-64-128 (default: the three of the README)",
    )
    sub.add_parser("all", help="stability, env and policy")
    args = ap.parse_args(argv)
    if args.what == "all":
        bench_stability(400, 0)
        bench_env(4, 0)
        bench_policy(5)
    elif args.what == "policy":
        bench_policy(args.repeats, tuple(args.widths) if args.widths else POLICY_WIDTHS)
    elif args.what == "stability":
        bench_stability(args.samples, args.seed, args.before)
    elif args.what == "env":
        bench_env(args.episodes, args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
