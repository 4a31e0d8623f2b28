"""Side contacts: learned solutions vs the engine and each ``side_normal_z`` rule (session i).

Usage, from the repository root:
    .venv/bin/python outputs/reference/certification/side_contacts/learned_falls.py POLICY.pt [POLICY.pt ...]

Runs every given policy (trained under the previous rule, side_normal_z 0.05) on the 15 tasks under that rule,
greedily once and 3 times each at epsilon 0.1 and 0.2 (torch seeded per task and episode), keeps the solved
episodes, and asks of each: does it stand in the engine at every step when placed exactly (bbrl.certify.stands),
and is every prefix robust-stable under each rule (bbrl.stability.check, the physics=robust contact model with
side_normal_z replaced). Writes rows.json next to this file and prints the counts (learned_falls.txt).
"""

import json
import sys
from collections import Counter
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from bbrl import config, stability
from bbrl.certify import stands
from bbrl.policy import load_policy
from bbrl.rollout import run_episode
from bbrl.world import DEFAULT_SETTINGS

torch.set_num_threads(1)
config.register()
with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
    cfg = compose("config", overrides=["env.physics.side_normal_z=0.05"])
env = config.env_from(cfg)
base = config.contact_from(cfg.env.physics)
rules = {z: base.replace(side_normal_z=z) for z in (0.05, 0.3, 0.55, 0.75, 0.9)}
policies = sys.argv[1:]
rows = []
for path in policies:
    for eps, n in ((0.0, 1), (0.1, 3), (0.2, 3)):
        pol = load_policy(path, epsilon=eps, feature_spec=env.feature_spec)
        for ti, task in enumerate(env.tasks):
            for k in range(n):
                torch.manual_seed(1000 * ti + k)
                r = run_episode(env, pol, ti, max_steps=None)
                if not r.solved:
                    continue
                blocks = r.blocks
                ok, fell = stands(blocks, DEFAULT_SETTINGS)
                acc = {}
                for z, c in rules.items():
                    acc[z] = all(
                        stability.check([b.polygon for b in blocks[: j + 1]], c, margin=False).stable
                        for j in range(len(blocks))
                    )
                rows.append(
                    {
                        "policy": path,
                        "eps": eps,
                        "task": task.name,
                        "stands": ok,
                        "fell_at": fell,
                        "accepted": {str(z): v for z, v in acc.items()},
                        "blocks": [b.as_dict() for b in blocks],
                    }
                )
(Path(__file__).parent / "rows.json").write_text(json.dumps(rows))
falls = [r for r in rows if not r["stands"]]
standing = [r for r in rows if r["stands"]]
print(f"{len(rows)} solved episodes, {len(falls)} fall in the engine")
for z in rules:
    print(
        f"side_normal_z={z}: accepts {sum(r['accepted'][str(z)] for r in falls)} of {len(falls)} falls, "
        f"rejects {sum(not r['accepted'][str(z)] for r in standing)} of {len(standing)} standing "
        f"({sorted(set(r['task'] for r in standing if not r['accepted'][str(z)]))})"
    )
print("falls by task", Counter(r["task"] for r in falls))
