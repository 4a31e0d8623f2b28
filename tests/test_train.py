"""Training (Algorithm 1) on the smoke profile: outputs, determinism, and resume after a stop."""

import csv
import json
import shutil

import pytest
from hydra import compose, initialize_config_dir

from bbrl.config import CONF_DIR, register
from bbrl.train import epsilon_at, lr_at, train

register()


def smoke_cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=["debug=smoke", *overrides])


def learning_columns(run_dir):
    """metrics.csv without the timing columns (wall-clock differs between runs)."""
    with open(run_dir / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in r.items() if not k.startswith("perf/")} for r in rows]


def records_and_metrics(run_dir):
    """records.csv and metrics.csv of a run, as rows."""
    with open(run_dir / "records.csv") as f:
        records = list(csv.DictReader(f))
    with open(run_dir / "metrics.csv") as f:
        return records, list(csv.DictReader(f))


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("smoke")
    summary = train(smoke_cfg(), run_dir)
    return run_dir, summary


def test_smoke_run_leaves_metrics_records_checkpoint_and_figures(smoke_run):
    run_dir, summary = smoke_run
    for name in ["metrics.csv", "records.csv", "meta.json", "config_resolved.yaml", "summary.json",
                 "statistics.png", "eval.json", "checkpoints/last.pt"]:  # fmt: skip
        assert (run_dir / name).exists(), name
    rows = learning_columns(run_dir)
    assert [r["episode"] for r in rows] == ["1", "2"]
    for key in ["train/solved_tasks", "train/mean_return", "train/mean_blocks", "loss/sf"]:
        assert key in rows[0]
    with open(run_dir / "metrics.csv") as f:
        assert {"perf/episode_s", "perf/env_steps_per_s"} <= set(next(csv.DictReader(f)))
    with open(run_dir / "records.csv") as f:
        records = list(csv.DictReader(f))
    assert len(records) == 2 * 2 and {r["task"] for r in records} == {"t01_column", "t13_keystone"}
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["seed"] == 0 and "torch" in meta["packages"] and "dirty" in meta["git"]
    assert set(summary) >= {"solved_at", "best", "best_episode", "wall_clock_s"}
    assert len(list((run_dir / "recordings").glob("*.rrd"))) == 2
    assert (run_dir / "logs").exists()


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("stopped")
    out = train(smoke_cfg("stop_after_episode=1"), run_dir)
    return run_dir, out


def test_same_seed_and_config_give_the_same_metrics(smoke_run, stopped_run):
    (run_dir, _), (stopped_dir, out) = smoke_run, stopped_run
    assert out["stopped_after"] == 1
    assert learning_columns(stopped_dir) == learning_columns(run_dir)[:1]


def test_a_stopped_run_resumes_to_the_metrics_of_an_uninterrupted_one(smoke_run, stopped_run, tmp_path):
    (run_dir, _), (stopped_dir, _) = smoke_run, stopped_run
    resumed = tmp_path / "run"
    shutil.copytree(stopped_dir, resumed)
    train(smoke_cfg(f"resume={resumed}"), tmp_path / "ignored")  # resume= picks the run directory
    assert learning_columns(resumed) == learning_columns(run_dir)
    with open(resumed / "records.csv") as f:
        assert len(list(csv.DictReader(f))) == 4
    assert not (tmp_path / "ignored").exists()


def test_epsilon_decays_linearly_then_stays():
    assert epsilon_at(0, 0.5, 0.05, 10) == 0.5
    assert epsilon_at(5, 0.5, 0.05, 10) == pytest.approx(0.275)
    assert epsilon_at(20, 0.5, 0.05, 10) == pytest.approx(0.05)


def test_the_learning_rate_falls_linearly_from_lr_to_lr_end_over_the_episodes():
    assert lr_at(1, 5e-4, 5e-5, 50) == pytest.approx(5e-4)
    assert lr_at(50, 5e-4, 5e-5, 50) == pytest.approx(5e-5)
    assert lr_at(25, 5e-4, 5e-5, 49) == pytest.approx(2.75e-4)  # halfway: the mean of the two
    assert lr_at(7, 5e-4, 5e-4, 50) == 5e-4  # lr_end = lr: constant (the paper)
    with pytest.raises(ValueError, match="agent.lr_end"):
        lr_at(1, 5e-4, 0.0, 50)


def test_the_optimiser_runs_each_episode_at_its_scheduled_learning_rate(tmp_path):
    train(smoke_cfg("agent.lr_end=1e-4", "agent.episodes=3", "logger.record=none"), tmp_path)
    with open(tmp_path / "metrics.csv") as f:
        lrs = [float(r["optim/lr"]) for r in csv.DictReader(f)]
    assert lrs == pytest.approx([5e-4, 3e-4, 1e-4])


def test_the_return_bound_is_refused_in_a_noisy_world(tmp_path):
    # an episode's return bounds Q* from below only when the world is deterministic
    cfg = smoke_cfg("agent.return_bound=true", "env.backend.noise_xz=0.01")
    with pytest.raises(ValueError, match="agent.return_bound=false"):
        train(cfg, tmp_path)


def test_a_checkpoint_that_predates_a_setting_is_refused_by_name(stopped_run, tmp_path):
    import torch

    stopped_dir = stopped_run[0]
    old = tmp_path / "old"
    shutil.copytree(stopped_dir, old)
    ckpt = torch.load(old / "checkpoints" / "last.pt", weights_only=False)
    del ckpt["config"]["agent"]["return_bound"]  # as written before the setting existed
    torch.save(ckpt, old / "checkpoints" / "last.pt")
    with pytest.raises(ValueError, match="predates the settings agent.return_bound"):
        train(smoke_cfg(f"resume={old}"), tmp_path / "ignored")


@pytest.mark.parametrize("store_greedy", [False, True])
def test_the_greedy_pass_is_stored_only_with_store_greedy(tmp_path, store_greedy):
    # every placement of every stored rollout is one transition: the buffer holds the explore rows' blocks,
    # plus the greedy rows' blocks exactly when agent.store_greedy (hindsight off: no relabelled copies)
    cfg = smoke_cfg("agent.epsilon_start=0.5", "agent.epsilon_end=0.5", "agent.hindsight=false",
                    f"agent.store_greedy={store_greedy}", "buffer.capacity=400", "logger.record=none")  # fmt: skip
    train(cfg, tmp_path)
    with open(tmp_path / "records.csv") as f:
        records = list(csv.DictReader(f))
    with open(tmp_path / "metrics.csv") as f:
        sizes = [int(r["buffer/size"]) for r in csv.DictReader(f)]
    blocks = {kind: [sum(int(r["n_blocks"]) for r in records if r["kind"] == kind and int(r["episode"]) <= e)
                     for e in (1, 2)] for kind in ("explore", "greedy")}  # fmt: skip
    assert min(blocks["greedy"]) > 0
    # the greedy pass of an episode runs after its update: its transitions are counted in that episode's size
    expected = [x + (g if store_greedy else 0) for x, g in zip(blocks["explore"], blocks["greedy"], strict=True)]
    assert sizes == expected


def test_restarted_rollouts_store_only_their_explored_steps_and_resume_exactly(tmp_path):
    # a task the last greedy pass failed gets agent.restarts rollouts from archived prefixes; the buffer holds
    # the explore rows' blocks plus each restart's blocks less the steps it replayed (hindsight off)
    over = ("agent.epsilon_start=0.5", "agent.epsilon_end=0.5", "agent.hindsight=false", "agent.restarts=2",
            "buffer.capacity=400", "logger.record=none")  # fmt: skip
    full = tmp_path / "full"
    train(smoke_cfg(*over), full)
    records, rows = records_and_metrics(full)
    first_pass = [r for r in records if r["episode"] == "1" and r["kind"] == "greedy"]
    failed_first = {r["task"] for r in first_pass if r["solved"] == "False"}
    restarts = [r for r in records if r["kind"] == "restart"]
    assert failed_first and {r["task"] for r in restarts} == failed_first  # t13 fails the smoke's first pass
    assert all(r["episode"] == "2" for r in restarts) and len(restarts) == 2 * len(failed_first)
    assert [int(r["train/restarts"]) for r in rows] == [0, len(restarts)]
    replayed = int(rows[1]["train/restart_replayed"])
    assert 2 <= replayed < sum(int(r["n_blocks"]) for r in restarts)
    explore = sum(int(r["n_blocks"]) for r in records if r["kind"] == "explore")
    assert int(rows[1]["buffer/size"]) == explore + sum(int(r["n_blocks"]) for r in restarts) - replayed
    # the archive and the last greedy pass travel in the checkpoint: a resumed run restarts the same way
    stopped = tmp_path / "stopped"
    train(smoke_cfg(*over, "stop_after_episode=1"), stopped)
    train(smoke_cfg(*over, f"resume={stopped}"), tmp_path / "ignored")
    assert learning_columns(stopped) == learning_columns(full)


SELF_IMITATION = ["tasks.names=[t01_column,t08_gate]", "agent.hindsight=false", "agent.guided_width=8",
                  "agent.solution_replays=2", "agent.episodes=4", "logger.record=none"]  # fmt: skip


def test_a_found_standing_solution_is_rebuilt_and_stored_again_while_the_greedy_pass_fails_its_task(tmp_path):
    run_dir = tmp_path / "run"
    train(smoke_cfg(*SELF_IMITATION), run_dir)
    records, rows = records_and_metrics(run_dir)
    by = {(r["episode"], r["kind"], r["task"]): r for r in records}
    # smoke (ε = 0, tiny untrained net): the greedy pass fails the gate, the width-8 search of episode 2 solves it
    assert by["1", "greedy", "t08_gate"]["solved"] == "False"
    found = by["2", "guided", "t08_gate"]
    assert found["solved"] == found["stands"] == "True"
    for e in ("3", "4"):  # from then on: rebuilt twice per episode while the greedy pass fails it, and not searched
        assert by[e, "greedy", "t08_gate"]["solved"] == "False"
        replays = [r for r in records if r["episode"] == e and r["kind"] == "replay"]
        assert [r["task"] for r in replays] == ["t08_gate", "t08_gate"]
        assert all((r["solved"], r["n_blocks"], r["return"]) == ("True", found["n_blocks"], found["return"])
                   for r in replays)  # fmt: skip
        assert not any(r["episode"] == e and r["kind"] == "guided" for r in records)
    assert [int(r["train/solution_replays"]) for r in rows] == [0, 0, 2, 2]
    # the buffer grows by each episode's greedy rollouts plus the search's plan, then the two rebuilt copies
    greedy = {e: sum(int(r["n_blocks"]) for r in records if r["episode"] == e and r["kind"] == "greedy") for e in "234"}
    size = [int(r["buffer/size"]) for r in rows]
    assert size[1] - size[0] == greedy["2"] + int(found["n_blocks"])
    assert size[2] - size[1] == greedy["3"] + 2 * int(found["n_blocks"])
    # a resumed run rebuilds the archived solution as well: the checkpoint carries it
    stopped = tmp_path / "stopped"
    train(smoke_cfg(*SELF_IMITATION, "stop_after_episode=3"), stopped)
    train(smoke_cfg(f"resume={stopped}"), tmp_path / "ignored")
    assert learning_columns(stopped) == learning_columns(run_dir)


def test_an_archived_solution_the_world_does_not_rebuild_is_refused_naming_the_task(tmp_path):
    import torch

    from bbrl import config
    from bbrl.archive import trajectory_of
    from bbrl.search import PlanError
    from bbrl.train import _replay_solution, make_learner

    cfg = smoke_cfg("tasks.names=[t01_column]", "agent.solution_replays=1")
    env = config.env_from(cfg)
    learner = make_learner(cfg.agent, cfg.buffer, env, 0, torch.device("cpu"))
    learner.solutions.add(0, trajectory_of([0], [("square", 99.0, 0.5, 0.0)], 1.0, True))
    with pytest.raises(PlanError, match="t01_column: the archived solution's block 0 is not the candidate"):
        _replay_solution(env, learner, 0, cfg)
    with pytest.raises(ValueError, match="agent.solution_replays must be >= 0"):
        train(smoke_cfg("agent.solution_replays=-1"), tmp_path / "negative")
    with pytest.raises(ValueError, match="agent.solution_replays > 0 rebuilds a found solution"):  # placement noise
        train(smoke_cfg("tasks.names=[t01_column]", "env=robot", "agent.solution_replays=1"), tmp_path / "noisy")
