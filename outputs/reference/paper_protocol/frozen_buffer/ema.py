"""Diagnostic: greedy pass with the online net and with EMA (Polyak) averages of it, on the frozen buffer."""
import copy, sys, time
import torch
from omegaconf import OmegaConf
from bbrl import config
from bbrl.rollout import run_episode
from bbrl.train import Timers, make_learner, restore_learner, update

ckpt_path, iters = sys.argv[1], int(sys.argv[2])
decays = [float(x) for x in sys.argv[3].split(",")]
torch.set_num_threads(1)
ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
cfg = OmegaConf.create(ckpt["config"])
env = config.env_from(cfg)
a = cfg.agent
learner = make_learner(a, cfg.buffer, env, int(cfg.seed), torch.device("cpu"))
restore_learner(ckpt, learner)
one = OmegaConf.merge(a, {"n_policy_iter": 1})
images = (learner.replay.task_images, learner.replay.reward_fields)
pol = learner.policy
pol.epsilon = 0.0
net = learner.net
emas = [copy.deepcopy(net.state_dict()) for _ in decays]
step0 = learner.optimizer.step
def step(*args, **kw):
    out = step0(*args, **kw)
    with torch.no_grad():
        sd = net.state_dict()
        for d, e in zip(decays, emas):
            for k, v in sd.items():
                if v.dtype.is_floating_point:
                    e[k].mul_(d).add_(v, alpha=1 - d)
                else:
                    e[k].copy_(v)
    return out
learner.optimizer.step = step
def greedy():
    rs = [run_episode(env, pol, ti, gamma=float(a.gamma)) for ti in range(len(env.tasks))]
    return f"{sum(r.solved for r in rs):2d} " + "".join("x" if r.solved else "." for r in rs)
for i in range(iters):
    update(learner, one, images, torch.device("cpu"), Timers())
    line = [str(learner.grad_steps), "online", greedy()]
    live = copy.deepcopy(net.state_dict())
    for d, e in zip(decays, emas):
        net.load_state_dict(e)
        line += [f"ema{d}", greedy()]
    net.load_state_dict(live)
    print(*line, flush=True)
