"""AssemblyEnv: specs, masks, termination, the backend seam, collectors and batched envs."""

import copy
import functools

import numpy as np
import pytest
import shapely
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import ActionMask, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from bbrl.backend import Backend, Execution, SimBackend
from bbrl.env import COLLAPSE, MAX_BLOCKS, SOLVED, ActionSetOverflow, AssemblyEnv
from bbrl.geometry import SHAPE_NAMES, Block, Pose
from bbrl.planners import RandomPolicy
from bbrl.rollout import run_episode
from bbrl.tasks import Task, benchmark, load_known_solutions

TASKS = benchmark()
SOLUTIONS = load_known_solutions()


def make_env(tasks=None, **kw):
    return AssemblyEnv(tasks or TASKS[:2], **kw)


@pytest.mark.parametrize("index", range(15))
def test_check_env_specs_passes_for_every_benchmark_task(index):
    check_env_specs(AssemblyEnv([TASKS[index]], seed=index))


def test_step_returns_every_declared_done_key_and_a_reward_of_shape_1():
    env = make_env()
    td = env.reset()
    td["action"] = torch.tensor(0)
    out = env._step(td)
    for key in env.full_done_spec.keys():
        assert key in out.keys(), key
    assert out["reward"].shape == torch.Size([1])
    assert out["reward"].dtype == torch.float32


def test_random_rollout_under_action_mask_never_picks_a_masked_index():
    env = TransformedEnv(make_env(seed=0), ActionMask())
    r = env.rollout(60, break_when_any_done=False)
    picked = r["action_mask"].gather(-1, r["action"].unsqueeze(-1)).squeeze(-1)
    assert picked.all()
    assert (r["action_mask"].sum(-1) > 0).all()


def test_masked_action_is_rejected_with_a_clear_error():
    env = make_env()
    td = env.reset()
    td["action"] = torch.tensor(int(td["action_mask"].sum()))  # first padded slot
    with pytest.raises(ValueError, match="masked"):
        env.step(td)


def test_known_solution_of_t01_terminates_as_solved():
    env = AssemblyEnv([TASKS[0]])
    td = env.reset()
    for k, block in enumerate(SOLUTIONS[TASKS[0].name]):
        params = td["candidate_params"][td["action_mask"]].numpy()
        d = np.abs(params[:, 1] - block.pose.x) + np.abs(params[:, 2] - block.pose.z)
        td["action"] = torch.tensor(int(np.argmin(d)))
        td = env.step(td)
        nxt = td["next"]
        last = k == len(SOLUTIONS[TASKS[0].name]) - 1
        assert bool(nxt["terminated"]) is last and not bool(nxt["truncated"])
        td = env.step_mdp(td)
    assert int(td["outcome"]) == SOLVED and int(td["targets_reached"]) == 1 and bool(td["done"])


def test_episode_is_truncated_at_max_blocks():
    env = AssemblyEnv([Task("high", ((0.0, 9.5),), max_blocks=2)], seed=0)
    r = env.rollout(5, break_when_any_done=True)
    assert r.shape[0] == 2
    assert bool(r["next", "truncated"][-1]) and not bool(r["next", "terminated"][-1])
    assert int(r["next", "outcome"][-1]) == MAX_BLOCKS


def test_more_feasible_placements_than_slots_raises_instead_of_truncating():
    with pytest.raises(ActionSetOverflow, match="k_max"):
        AssemblyEnv([TASKS[0]], k_max=10).reset()


def pixel_centres(d=64):
    """Shapely points at the pixel centres: column j at x = -5 + (j + 1/2) 10/d, row i at z = 10 - (i + 1/2) 10/d."""
    c = (np.arange(d) + 0.5) * 10 / d
    return shapely.points(*np.meshgrid(-5 + c, 10 - c))


def decoded(params):
    """The block of one ``candidate_params`` / ``blocks`` row (shape index, x, z, theta)."""
    shape, x, z, theta = (float(v) for v in params)
    return Block(SHAPE_NAMES[int(shape)], Pose(x, z, theta))


def test_candidates_are_the_images_of_the_decoded_placements():
    env = make_env()
    td = env.rand_step(env.reset())["next"]  # a state with a block, so candidates stack too
    n = int(td["action_mask"].sum())
    assert n > 0 and not td["candidates"][n:].any() and not td["candidate_params"][n:].any()
    centres = pixel_centres()
    for k in range(n):
        block = decoded(td["candidate_params"][k])
        truth = shapely.covers(shapely.Polygon(block.polygon), centres)  # pixel-centre rule, by shapely
        assert np.array_equal(td["candidates"][k].numpy(), truth), k


def test_reset_can_pick_a_given_task_and_round_robin_otherwise():
    env = make_env(TASKS[:3])
    assert [int(env.reset()["task_index"]) for _ in range(4)] == [0, 1, 2, 0]
    td = env.reset(TensorDict({"task_index": torch.tensor([2])}, batch_size=[]))
    assert int(td["task_index"]) == 2


def test_same_seed_gives_the_same_rollout():
    def run():
        env = make_env(TASKS, seed=3, task_order="random", backend=SimBackend(noise_xz=0.01, seed=3))
        return env.rollout(25, policy=RandomPolicy(seed=3), break_when_any_done=False)

    a, b = run(), run()
    assert torch.equal(a["action"], b["action"]) and torch.equal(a["task_index"], b["task_index"])
    assert torch.equal(a["next", "blocks"], b["next", "blocks"])


class ShiftedBackend(Backend):
    """Lands every block 0.25 to the right of its command and says so in its report (floor blocks stay valid)."""

    def execute(self, task, blocks, command):
        landed = Block(command.shape, Pose(command.pose.x + 0.25, command.pose.z, command.pose.theta))
        return Execution((*blocks, landed), landed, info={"offset": 0.25, "note": "shifted"})


def floor_square_at(td, x):
    """The action index of the unturned square on the floor at ``x``."""
    p = td["candidate_params"][td["action_mask"]].numpy()
    (hit,) = np.nonzero((p[:, 0] == SHAPE_NAMES.index("square")) & np.isclose(p[:, 1:], [x, 0.5, 0.0]).all(1))
    return int(hit[0])


def test_the_env_continues_from_the_executed_state_not_the_commanded_one():
    env = AssemblyEnv([TASKS[0]], backend=ShiftedBackend())
    td = env.reset()
    td["action"] = torch.tensor(floor_square_at(td, 0.0))
    nxt = env.step(td)["next"]
    assert int(nxt["n_blocks"]) == 1 and decoded(nxt["blocks"][0]) == Block("square", Pose(0.25, 0.5, 0.0))
    # Squares stacked on the executed block sit at its x plus the offsets; from the command they would not.
    p = nxt["candidate_params"][nxt["action_mask"]].numpy()
    on_top = p[(p[:, 0] == SHAPE_NAMES.index("square")) & np.isclose(p[:, 2], 1.5) & np.isclose(p[:, 3] % 90, 0)]
    assert len(on_top) and set(np.round(on_top[:, 1] - 0.25, 9)) <= {-1.0, -0.5, 0.0, 0.5, 1.0}
    assert 0.25 in on_top[:, 1]


def test_the_backend_report_is_in_the_tensordict_and_a_reset_clears_it():
    env = AssemblyEnv([TASKS[0]], backend=ShiftedBackend())
    td = env.reset()
    assert td["execution_info"] == {} and td["collapse_reason"] == ""
    td["action"] = torch.tensor(floor_square_at(td, 0.0))
    nxt = env.step(td)["next"]
    assert nxt["execution_info"] == {"offset": 0.25, "note": "shifted"} and nxt["collapse_reason"] == ""
    assert env.reset()["execution_info"] == {}


def test_a_rollout_reports_command_execution_and_backend_info_from_the_tensordicts():
    env = AssemblyEnv([Task("low", ((0.6, 0.5),), max_blocks=3)], backend=ShiftedBackend())
    r = run_episode(env, lambda td: td.set("action", torch.tensor(floor_square_at(td, 0.0))), 0, max_steps=1)
    (step,) = r.steps
    assert step.commanded == {"shape": "square", "x": 0.0, "z": 0.5, "theta": 0.0}
    assert step.executed == {"shape": "square", "x": 0.25, "z": 0.5, "theta": 0.0}
    assert step.info == {"offset": 0.25, "note": "shifted"}
    assert r.outcome == "solved" and r.n_blocks == 1  # the executed block covers the target, the command would not


def test_state_dict_restores_the_task_order_and_the_backend_noise():
    def rollout(env):
        return env.rollout(12, policy=RandomPolicy(seed=5), break_when_any_done=False, auto_reset=False,
                           tensordict=env.reset())  # fmt: skip

    env = AssemblyEnv(TASKS, seed=1, task_order="random", backend=SimBackend(noise_xz=0.01, seed=2))
    for _ in range(3):
        env.reset()  # move the RNGs away from their seeds
    state = copy.deepcopy(env.state_dict())
    first = rollout(env)
    again = AssemblyEnv(TASKS, seed=99, task_order="random", backend=SimBackend(noise_xz=0.01, seed=98))
    again.load_state_dict(state)
    second = rollout(again)
    assert torch.equal(first["task_index"], second["task_index"])
    assert torch.equal(first["next", "blocks"], second["next", "blocks"])
    assert not torch.equal(first["next", "blocks"], rollout(again)["next", "blocks"])  # the noise goes on


class CollapsingBackend(Backend):
    """Places the command and reports that the structure fell."""

    def execute(self, task, blocks, command):
        return Execution((*blocks, command), command, collapsed=True)


def test_a_collapse_seen_by_the_backend_is_named_in_the_tensordict():
    env = AssemblyEnv([TASKS[0]], backend=CollapsingBackend())
    td = env.reset()
    td["action"] = torch.tensor(0)
    nxt = env.step(td)["next"]
    assert int(nxt["outcome"]) == COLLAPSE and nxt["collapse_reason"] == "backend"
    assert env.reset()["collapse_reason"] == ""


class FallingBackend(Backend):
    """Reports that the placed block fell over onto the floor beside the structure."""

    def execute(self, task, blocks, command):
        landed = Block(command.shape, Pose(command.pose.x + 2.0, 0.5, 90.0))
        return Execution((*blocks, landed), landed, info={"collapse_reason": "blocks [0] fell"}, collapsed=True)


class IntoObstacleBackend(Backend):
    """Reports the block standing inside the task's first obstacle (it slid there)."""

    def execute(self, task, blocks, command):
        centre = task.obstacle_polygons[0].mean(0)
        landed = Block("square", Pose(float(centre[0]), float(centre[1]), 0.0))
        return Execution((*blocks, landed), landed)


def test_a_collapse_the_backend_reports_ends_the_episode_with_its_reason():
    env = AssemblyEnv([TASKS[0]], backend=FallingBackend())
    td = env.reset()
    td["action"] = torch.tensor(0)
    nxt = env.step(td)["next"]
    assert bool(nxt["terminated"]) and int(nxt["outcome"]) == COLLAPSE
    assert env.last_collapse_reason == "blocks [0] fell"


def test_an_observed_block_touching_an_obstacle_ends_the_episode_as_a_collapse():
    task = next(t for t in TASKS if len(t.obstacle_polygons))
    env = AssemblyEnv([task], backend=IntoObstacleBackend())
    td = env.reset()
    td["action"] = torch.tensor(0)
    nxt = env.step(td)["next"]
    assert int(nxt["outcome"]) == COLLAPSE and env.last_collapse_reason == "obstacle"


def test_env_runs_inside_a_torchrl_collector():
    env = make_env(seed=0)
    collector = Collector(
        env, RandomPolicy(seed=0), frames_per_batch=8, total_frames=16, auto_register_policy_transforms=False
    )
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and batches[0].shape == torch.Size([8])
    assert batches[0]["candidates"].dtype == torch.bool


def test_env_runs_under_serial_and_parallel_env():
    make = functools.partial(AssemblyEnv, TASKS[:2], seed=0)
    serial = SerialEnv(2, make)
    r = serial.rollout(3, policy=RandomPolicy(seed=0), break_when_any_done=False)
    assert r.shape == torch.Size([2, 3])
    serial.close()
    par = ParallelEnv(2, make, mp_start_method="fork")
    r = par.rollout(3, policy=RandomPolicy(seed=0), break_when_any_done=False)
    assert r.shape == torch.Size([2, 3]) and r["action_mask"].any(-1).all()
    par.close()


def test_candidate_ends_marks_exactly_the_placements_that_finish_the_episode():
    task = Task("low", ((0.0, 0.5),))  # any block covering (0, 0.5) on the floor solves it
    env = AssemblyEnv([task])
    td = env.reset()
    n = int(td["action_mask"].sum())
    target = shapely.Point(0.0, 0.5)
    truth = [shapely.Polygon(decoded(p).polygon).covers(target) for p in td["candidate_params"][:n]]
    assert td["candidate_ends"][:n].tolist() == truth
    assert any(truth) and not all(truth) and not td["candidate_ends"][n:].any()
    one_left = AssemblyEnv([Task("high", ((0.0, 9.0),), max_blocks=1)])
    td = one_left.reset()
    assert td["candidate_ends"][: int(td["action_mask"].sum())].all()  # the last block of the budget


def test_candidate_reach_counts_the_targets_not_yet_reached_that_each_placement_covers():
    # two targets on the floor layer 1.0 apart, and a third higher up
    task = Task("three", ((-2.0, 0.5), (-1.0, 0.5), (3.0, 4.0)))
    env = AssemblyEnv([task])
    td = env.reset()
    n = int(td["action_mask"].sum())
    points = [shapely.Point(-2.0, 0.5), shapely.Point(-1.0, 0.5)]
    truth = [sum(shapely.Polygon(decoded(p).polygon).covers(q) for q in points) for p in td["candidate_params"][:n]]
    assert td["candidate_reach"][:n].tolist() == truth and not td["candidate_reach"][n:].any()
    assert set(truth) == {0, 1, 2}  # a flat trapezoid on the floor covers both points
    # after placing a block on (-2, 0.5), only (-1, 0.5) still counts; the reward of that block included B
    polys = [shapely.Polygon(decoded(p).polygon) for p in td["candidate_params"][:n]]
    i = next(k for k, q in enumerate(polys) if q.covers(points[0]) and not q.covers(points[1]))
    td["action"] = torch.tensor(i)
    out = env.step(td)["next"]
    img = td["candidates"][i].numpy()[None]
    from bbrl.features import rewards

    expected = float(rewards(img, td["reward_field"][0].numpy())[0]) + env.feature_spec.reach_bonus
    assert float(out["reward"]) == pytest.approx(expected, rel=1e-5)
    m = int(out["action_mask"].sum())
    truth = [int(shapely.Polygon(decoded(p).polygon).covers(points[1])) for p in out["candidate_params"][:m]]
    assert out["candidate_reach"][:m].tolist() == truth


class _LeftOnly(SimBackend):
    """A backend that can reach only the left half of the space (x < 0)."""

    def admissible(self, task, blocks, candidates):
        return np.array([c.pose.x < 0 for c in candidates])


def test_placements_the_backend_cannot_make_are_removed_from_the_action_set_before_the_choice():
    task = benchmark()[0]
    free = AssemblyEnv([task]).reset()
    env = AssemblyEnv([task], backend=_LeftOnly())
    td = env.reset()
    n_free, n = int(free["action_mask"].sum()), int(td["action_mask"].sum())
    xs_free = free["candidate_params"][:n_free, 1]
    assert n == int((xs_free < 0).sum()) and 0 < n < n_free
    assert (td["candidate_params"][:n, 1] < 0).all()
    # the images follow the kept placements
    params = td["candidate_params"][:n].numpy()
    from bbrl.features import rasterize_params

    assert np.array_equal(td["candidates"][:n].numpy(), rasterize_params(params, env.feature_spec))


class _WrongLength(SimBackend):
    def admissible(self, task, blocks, candidates):
        return np.ones(len(candidates) + 1, bool)


def test_an_admissibility_mask_of_the_wrong_length_is_a_clear_error():
    with pytest.raises(ValueError, match="admissible returned"):
        AssemblyEnv([benchmark()[0]], backend=_WrongLength()).reset()
