"""Diagnostic: from a training checkpoint, more policy iterations on the frozen buffer; greedy pass after each."""
import sys, time
import torch
from omegaconf import OmegaConf
from bbrl import config
from bbrl.rollout import run_episode
from bbrl.train import Timers, make_learner, restore_learner, update

ckpt_path, iters = sys.argv[1], int(sys.argv[2])
over = dict(kv.split("=", 1) for kv in sys.argv[3:])
torch.set_num_threads(1)
ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
cfg = OmegaConf.create(ckpt["config"])
for k, v in over.items():
    cfg.agent[k] = type(cfg.agent[k])(v) if not isinstance(cfg.agent[k], bool) else v == "true"
env = config.env_from(cfg)
a = cfg.agent
learner = make_learner(a, cfg.buffer, env, int(cfg.seed), torch.device("cpu"))
restore_learner(ckpt, learner)
lr = float(over.get("lr", learner.optimizer.param_groups[0]["lr"]))
for g in learner.optimizer.param_groups:
    g["lr"] = lr
one = OmegaConf.merge(a, {"n_policy_iter": 1})
images = (learner.replay.task_images, learner.replay.reward_fields)
pol = learner.policy
pol.epsilon = 0.0
def greedy():
    rs = [run_episode(env, pol, ti, gamma=float(a.gamma)) for ti in range(len(env.tasks))]
    return sum(r.solved for r in rs), "".join("x" if r.solved else "." for r in rs)
print("episode", ckpt["episode"], "buffer", len(learner.replay), "lr", lr, flush=True)
print(0, *greedy(), flush=True)
for i in range(iters):
    t = time.time()
    update(learner, one, images, torch.device("cpu"), Timers())
    print(learner.grad_steps, *greedy(), f"{time.time()-t:.0f}s", flush=True)
