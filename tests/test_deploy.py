"""bbrl.deploy: the closed loop on a simulated cell (SimDriver + SyntheticCamera + ArUco perception), in-process.

Ground truth is the SimDriver's world, snapshotted after every step by wrapping the backend
of the env that deploy builds; the step log, the summary and the recordings are checked
against it, never against the loop's own observations.
"""

import json
import logging
import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from bbrl.assembly import Assembly
from bbrl.config import CONF_DIR, physics_from, register, tasks_from
from bbrl.deploy import deploy, deploy_env
from bbrl.evaluate import policy_from
from bbrl.geometry import Pose
from bbrl.planners import BeamPolicy, GreedyPolicy, RandomPolicy
from bbrl.recording import entity_rows
from bbrl.tasks import task_by_name
from robot.drivers import DryRunDriver, SimDriver
from robot.rws_client import RwsTimeout

register()

FAST = ("policy=beam", "beam_width=16")


def cfg_for(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("deploy", overrides=[*FAST, *overrides])


def read_steps(run_dir):
    return [json.loads(line) for line in (run_dir / "steps.jsonl").read_text().splitlines()]


def _xz(p):
    return (p["x"], p["z"]) if isinstance(p, dict) else (p.x, p.z)


def dist(a, b):
    """Position distance of two poses, each a Pose or a step-log dict."""
    (ax, az), (bx, bz) = _xz(a), _xz(b)
    return math.hypot(ax - bx, az - bz)


class Cell:
    """The env that deploy would build, captured and passed to it; ``changes`` alter its backend first.

    ``truth[k]``: marker id → true block in the driver's world after the k-th completed ``execute``;
    ``episodes``: how many resets the driver has seen.
    """

    def __init__(self):
        self.env = None
        self.changes = []
        self.truth = []
        self.episodes = 0

    @property
    def backend(self):
        return self.env.backend

    def deploy(self, cfg, run_dir):
        """``deploy(cfg, run_dir)`` on the env that ``deploy_env`` builds for it, watched."""
        return deploy(cfg, run_dir, env=self.make(cfg, run_dir))

    def make(self, cfg, run_dir):
        self.env = deploy_env(cfg, tasks_from(cfg.tasks), run_dir)
        backend, driver = self.env.backend, self.env.backend.driver
        execute, reset = backend.execute, driver.reset

        def execute_and_look(task, blocks, command):
            ex = execute(task, blocks, command)
            self.truth.append({p.marker_id: p.block for p in driver.world})
            return ex

        def counting_reset():
            reset()
            self.episodes += 1

        backend.execute, driver.reset = execute_and_look, counting_reset
        for change in self.changes:
            change(backend)
        return self.env


@pytest.fixture
def cell():
    return Cell()


def test_closed_loop_observes_the_true_blocks_and_writes_log_frames_recordings_and_summary(tmp_path, cell):
    cfg = cfg_for("env=robot", "robot=sim", "tasks.names=[t01_column]", "trials=2")
    summary = cell.deploy(cfg, tmp_path)
    assert isinstance(cell.backend.driver, SimDriver)
    lines = read_steps(tmp_path)
    assert len(lines) == len(cell.truth) >= 4  # one line per step, two episodes of at least two blocks
    true_offsets = []
    for line, truth in zip(lines, cell.truth, strict=True):
        assert set(line) >= {"commanded", "detected", "observed", "offset", "residuals", "missed", "timings"}
        true = truth[line["marker_id"]]
        assert line["observed_source"] == "camera" and line["missed"] == [] and not line["collapse"]
        assert dist(line["observed"], true.pose) < 0.01  # perception sees where the block really is
        assert abs(line["observed"]["theta"] - true.pose.theta) < 1.0
        assert dist(line["detected"], true.pose) < 0.01
        true_offsets.append(dist(line["commanded"], true.pose))
        assert line["offset"] == pytest.approx(true_offsets[-1], abs=0.01)
        assert 0 <= line["residuals"][str(line["marker_id"])] < 0.01
        assert set(line["timings"]) >= {"pick", "place", "capture", "detect", "total"} and line["policy_s"] > 0
        assert (tmp_path / "frames").is_dir() and line["frame"].startswith(str(tmp_path / "frames"))
    assert max(true_offsets) > 1e-3  # the cell is noisy: the loop really went on from observations
    assert len(list((tmp_path / "frames").glob("*.png"))) == len(lines)
    # Every episode ends solved in the true world too: its true blocks reach the targets and stand (none of
    # them moved in the driver's world during the last step).
    task = task_by_name("t01_column")
    ends = [k for k, line in enumerate(lines) if line["outcome"] != "running"]
    assert len(ends) == 2 and ends[-1] == len(lines) - 1
    for k in ends:
        true_blocks = tuple(cell.truth[k][i] for i in sorted(cell.truth[k]))
        before = cell.truth[k - 1] if lines[k]["step"] > 0 else {}
        stood = all(dist(cell.truth[k][i].pose, b.pose) < 0.01 for i, b in before.items())
        solved = Assembly(task, true_blocks).solved(0.03) and stood
        assert (lines[k]["outcome"] == "solved") == solved
    for trial in range(2):
        rows = entity_rows(tmp_path / "recordings" / f"t01_column_trial{trial}.rrd")
        n = sum(line["trial"] == trial for line in lines)
        assert rows["/camera/image"] == n and rows["/camera/detected"] == n
    saved = json.loads((tmp_path / "deploy_summary.json").read_text())
    assert saved == json.loads(json.dumps(summary))
    e = saved["tasks"]["t01_column"]
    assert e["trials"] == 2 and e["successes"] == sum(lines[k]["outcome"] == "solved" for k in ends)
    assert e["avg_offset"] == pytest.approx(sum(true_offsets) / len(true_offsets), abs=0.005)
    assert e["max_offset"] == pytest.approx(max(true_offsets), abs=0.005)
    assert saved["totals"]["tasks"] == 1 and saved["totals"]["trials"] == 2
    assert saved["totals"]["successes"] == e["successes"] and saved["totals"]["n_offsets"] == len(lines)
    assert saved["settings"]["driver"]["noise_xz"] == cfg.robot.driver.noise_xz


def test_robot_sim_env_meets_its_torchrl_specs(tmp_path):
    cfg = cfg_for("env=robot", "robot=sim", "tasks.names=[t01_column,t10_wall]")
    env = deploy_env(cfg, tasks_from(cfg.tasks), tmp_path)
    try:
        check_env_specs(env, seed=0)
    finally:
        env.close()


def test_dry_run_walks_a_whole_episode_and_logs_every_command(tmp_path, cell, caplog):
    caplog.set_level(logging.INFO, logger="robot.drivers")
    summary = cell.deploy(cfg_for("robot=dry_run", "tasks.names=[t02_tower]", "record=false"), tmp_path)
    driver = cell.backend.driver
    assert isinstance(driver, DryRunDriver)
    lines = read_steps(tmp_path)
    assert lines[-1]["outcome"] == "solved" and summary["totals"]["successes"] == 1
    assert [c["command"] for c in driver.commands] == ["reset"] + ["pick", "place", "retreat"] * len(lines)
    places = [c for c in driver.commands if c["command"] == "place"]
    for line, sent in zip(lines, places, strict=True):
        assert (sent["x"], sent["z"], sent["theta"]) == pytest.approx(
            (line["commanded"]["x"], line["commanded"]["z"], line["commanded"]["theta"]), abs=1e-6
        )
        assert line["observed_source"] == "commanded" and line["observed"] == line["commanded"]
    assert sum("dry run: would send place" in r.getMessage() for r in caplog.records) == len(lines)
    # Nothing moved, so nothing was measured: no made-up zero offsets in the summary.
    assert summary["tasks"]["t02_tower"]["avg_offset"] is None and summary["totals"]["n_offsets"] == 0


def test_missed_markers_keep_their_last_pose_and_the_episode_goes_on(tmp_path, cell):
    hidden = []

    def log_hidden(backend):
        execute = backend.execute

        def wrapped(*args):
            ex = execute(*args)
            hidden.append(set(backend.camera.last_missed))  # which markers the camera really left out
            return ex

        backend.execute = wrapped

    cell.changes.append(log_hidden)
    cfg = cfg_for("tasks.names=[t02_tower]", "robot.camera.miss_prob=0.35", "record=false", "frames=false")
    summary = cell.deploy(cfg, tmp_path)
    lines = read_steps(tmp_path)
    assert len(lines) == len(hidden) == len(cell.truth)
    new_missed = [k for k, line in enumerate(lines) if line["marker_id"] in hidden[k]]
    old_missed = [k for k, line in enumerate(lines) if hidden[k] - {line["marker_id"]}]
    assert new_missed and old_missed and new_missed[0] < len(lines) - 1  # the seed exercises both cases mid-episode
    for k, line in enumerate(lines):
        assert set(line["missed"]) == hidden[k] and not line["collapse"]
        m = line["marker_id"]
        if m in hidden[k]:  # not seen: it keeps its commanded pose, and no offset is made up for it
            assert line["detected"] is None and line["observed"] == line["commanded"]
        else:
            assert dist(line["observed"], cell.truth[k][m].pose) < 0.01
    assert lines[-1]["outcome"] == "solved"
    # At the end every block holds its last observation: the truth if the camera ever saw it, else its command.
    for line, block in zip(lines, cell.env.assembly.blocks, strict=True):
        m = line["marker_id"]
        if all(m in hidden[k] for k in range(line["step"], len(lines))):
            assert dist(block.pose, line["commanded"]) < 1e-6
        else:
            assert dist(block.pose, cell.truth[-1][m].pose) < 0.01
    e = summary["tasks"]["t02_tower"]
    assert e["missed_markers"] == sum(len(h) for h in hidden) and e["n_offsets"] == len(lines) - len(new_missed)


def test_a_pick_that_fails_beyond_its_retries_aborts_the_episode_and_the_run_goes_on(tmp_path, cell):
    def change(backend):
        driver, place, reset = backend.driver, backend.driver.place, backend.driver.reset

        def place_then_lose_vacuum(pose, approach=None):
            place(pose, approach)
            driver.pick_failure_prob = 1.0 if cell.episodes == 1 else 0.0  # every pick after the first block fails

        def reset_with_vacuum():
            reset()
            driver.pick_failure_prob = 0.0

        driver.place, driver.reset = place_then_lose_vacuum, reset_with_vacuum

    cell.changes.append(change)
    summary = cell.deploy(cfg_for("tasks.names=[t01_column,t10_wall]", "frames=false"), tmp_path)
    lines = read_steps(tmp_path)
    first = [line for line in lines if line["task"] == "t01_column"]
    assert [line["outcome"] for line in first] == ["running", "aborted"]
    assert first[0]["error"] is None and first[0]["observed"] is not None  # the line before the failure is kept
    assert first[1]["pick_attempts"] == 3 and "pick failed after 3 attempts" in first[1]["error"]
    assert first[1]["observed"] is None
    assert len(cell.truth[1]) == 1  # nothing was placed by the aborted step
    assert [line["outcome"] for line in lines if line["task"] == "t10_wall"][-1] == "solved"
    assert summary["tasks"]["t01_column"]["outcomes"] == ["aborted"]
    assert summary["tasks"]["t10_wall"]["outcomes"] == ["solved"]
    assert entity_rows(tmp_path / "recordings" / "t01_column_trial0.rrd")["/camera/image"] == 1


def test_an_rws_timeout_in_place_aborts_the_step_keeping_its_log_and_the_run_goes_on(tmp_path, cell):
    def change(backend):
        driver, place = backend.driver, backend.driver.place
        placed = [0]

        def place_until_timeout(pose, approach=None):
            if cell.episodes == 1 and placed[0] == 1:
                raise RwsTimeout("place: the controller did not set bDone within 60 s; RAPID execution was stopped")
            placed[0] += 1
            place(pose, approach)

        driver.place = place_until_timeout

    cell.changes.append(change)
    summary = cell.deploy(cfg_for("tasks.names=[t01_column,t10_wall]", "frames=false"), tmp_path)
    lines = read_steps(tmp_path)
    first = [line for line in lines if line["task"] == "t01_column"]
    assert len(first) == 2 and first[0]["outcome"] == "running" and first[0]["observed"] is not None
    assert first[1]["outcome"] == "aborted" and first[1]["step"] == 1 and "bDone" in first[1]["error"]
    assert summary["tasks"]["t01_column"]["outcomes"] == ["aborted"]
    assert summary["tasks"]["t01_column"]["blocks"] == [len(cell.truth[0])] == [1]
    # The run goes on: t10 runs to its own end (which one depends on the noise draws left after the abort).
    last = [line["outcome"] for line in lines if line["task"] == "t10_wall"][-1]
    assert last not in ("running", "error") and summary["tasks"]["t10_wall"]["outcomes"] == [last]


def test_a_camera_fault_ends_the_episode_as_an_error_keeping_its_log_and_the_run_goes_on(tmp_path, cell):
    def change(backend):
        camera, capture = backend.camera, backend.camera.capture
        captured = [0]

        def capture_until_the_cable_breaks():
            captured[0] += 1
            if cell.episodes == 1 and captured[0] == 3:  # the reset's check, the first step, then this one
                raise RuntimeError("camera returned no frame")
            return capture()

        camera.capture = capture_until_the_cable_breaks

    cell.changes.append(change)
    summary = cell.deploy(cfg_for("tasks.names=[t01_column,t10_wall]", "frames=false"), tmp_path)
    lines = read_steps(tmp_path)
    first = [line for line in lines if line["task"] == "t01_column"]
    assert len(first) == 2 and first[0]["outcome"] == "running" and first[0]["observed"] is not None
    assert first[1]["outcome"] == "error" and first[1]["error_type"] == "RuntimeError" and first[1]["step"] == 1
    assert first[1]["error"] == "camera returned no frame"
    assert summary["tasks"]["t01_column"]["outcomes"] == ["error"]
    assert summary["tasks"]["t01_column"]["blocks"] == [1]  # the block of the finished step
    assert [line["outcome"] for line in lines if line["task"] == "t10_wall"][-1] == "solved"
    assert summary["totals"]["outcomes"] == {"error": 1, "solved": 1}
    rows = entity_rows(tmp_path / "recordings" / "t01_column_trial0.rrd")  # closed and readable
    assert rows["/camera/image"] == 1


def test_a_block_that_falls_ends_the_episode_as_a_collapse_and_the_run_goes_on(tmp_path, cell):
    def change(backend):
        driver, place = backend.driver, backend.driver.place
        placed = [0]

        def place_one_off_its_support(pose, approach=None):
            placed[0] += 1
            if cell.episodes == 1 and placed[0] == 2:
                pose = Pose(pose.x + 0.7, pose.z, pose.theta)  # the second block lands far past its support edge
            place(pose, approach)

        driver.place = place_one_off_its_support

    cell.changes.append(change)
    summary = cell.deploy(cfg_for("tasks.names=[t01_column,t10_wall]", "frames=false", "record=false"), tmp_path)
    lines = read_steps(tmp_path)
    first = [line for line in lines if line["task"] == "t01_column"]
    assert [line["outcome"] for line in first] == ["running", "collapse"]
    fell = first[1]
    true = cell.truth[1][fell["marker_id"]]
    assert dist(true.pose, fell["commanded"]) > 0.5  # it really fell: the truth is far from the command
    assert fell["collapse"] and fell["moved"] == [fell["marker_id"]]
    assert dist(fell["observed"], true.pose) < 0.01  # and it is seen where it fell
    assert [line["outcome"] for line in lines if line["task"] == "t10_wall"][-1] == "solved"
    e = summary["tasks"]["t01_column"]
    assert e["outcomes"] == ["collapse"] and e["collapses"] == 1 and e["collapse_kinds"] == ["fell"]
    assert e["n_offsets"] == 1 and e["max_offset"] < 0.1  # the fallen block is no placement offset


def test_deploy_runs_the_planner_and_the_backend_its_config_describes(tmp_path, monkeypatch):
    # Spy on the objects deploy() really uses: every setting must reach them when they are built.
    seen = []
    choose = BeamPolicy.choose

    def watched_choose(self, td):
        seen.append((self.width, self.plan_tolerance, self.plan_angle_tolerance_deg))
        return choose(self, td)

    monkeypatch.setattr(BeamPolicy, "choose", watched_choose)
    cell = Cell()
    cfg = cfg_for("env=robot", "robot=dry_run", "tasks.names=[t01_column]", "beam_width=9", "plan_tolerance=0.07",
                  "plan_angle_tolerance_deg=2.5", "record=false", "frames=false")  # fmt: skip
    cell.deploy(cfg, tmp_path)
    assert seen and set(seen) == {(9, 0.07, 2.5)}
    assert cell.backend.frames_dir is None and not (tmp_path / "frames").exists()
    framed = Cell()
    framed.deploy(cfg_for("env=robot", "robot=dry_run", "tasks.names=[t01_column]", "record=false"), tmp_path / "f")
    assert framed.backend.frames_dir == tmp_path / "f" / "frames" and any((tmp_path / "f" / "frames").iterdir())


def test_where_the_planner_finds_no_plan_is_written_to_the_deploy_summary(tmp_path, monkeypatch):
    # a planner that never finds a plan: every decision falls back, and the summary says where
    import bbrl.planners
    from bbrl.search import SearchResult

    def no_plan(task, physics, **kwargs):
        return SearchResult(task.name, False, (), 0.0, 0, 0.0, 1)

    monkeypatch.setattr(bbrl.planners, "best_plan", no_plan)
    cfg = cfg_for("env=robot", "robot=dry_run", "tasks.names=[t01_column]", "record=false", "frames=false",
                  "max_steps=2")  # fmt: skip
    summary = Cell().deploy(cfg, tmp_path)
    at = summary["tasks"]["t01_column"]["no_plan_at_blocks"]
    assert at[:2] == [0, 1]  # no plan from the empty state, then none from one observed block
    assert summary["totals"]["no_plan"] == len(at)
    saved = json.loads((tmp_path / "deploy_summary.json").read_text())
    assert saved["tasks"]["t01_column"]["no_plan_at_blocks"] == at
    # the planner's noise-robustness counters reach the summary too (none here: there was never a plan)
    assert saved["tasks"]["t01_column"]["robust_replans"] == 0 and saved["totals"]["falling_plans"] == 0


def test_the_planners_counters_are_summed_per_task_and_in_the_totals():
    from bbrl.deploy import summarize_deploy
    from bbrl.rollout import EpisodeResult

    def result(task):
        return EpisodeResult(task, 0, True, 3, 1.0, 1.0, "solved", [], 0.1)

    results = [result("a"), result("a"), result("b")]
    counters = [{"robust_replans": 2, "falling_plans": 0, "stored_plans": 1},
                {"robust_replans": 1, "falling_plans": 1, "stored_plans": 0}, None]  # fmt: skip
    s = summarize_deploy(results, counters=counters)
    assert (s["tasks"]["a"]["robust_replans"], s["tasks"]["a"]["falling_plans"], s["tasks"]["a"]["stored_plans"]) == (
        3,
        1,
        1,
    )
    assert (s["tasks"]["b"]["robust_replans"], s["tasks"]["b"]["falling_plans"]) == (0, 0)  # not a planner
    assert (s["totals"]["robust_replans"], s["totals"]["falling_plans"], s["totals"]["stored_plans"]) == (3, 1, 1)


@pytest.mark.parametrize("name", ["evaluate", "deploy"])
def test_every_policy_setting_reaches_the_policy_it_builds(name):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        base = ["env=robot", "robot=sim"] if name == "deploy" else []
        cfg = compose(name, overrides=[*base, "policy=beam", "beam_width=5", "plan_tolerance=0.03",
                                       "plan_angle_tolerance_deg=1.5", "plan_noise_draws=3", "plan_noise_fraction=0.9",
                                       "tasks.names=[t02]"])  # fmt: skip
    tasks = tasks_from(cfg.tasks)
    physics = physics_from(cfg.env.physics)
    beam = policy_from(cfg, tasks, physics)
    assert isinstance(beam, BeamPolicy) and beam.tasks == tasks and beam.physics == physics
    assert (beam.width, beam.plan_tolerance, beam.plan_angle_tolerance_deg, beam.noise_draws) == (5, 0.03, 1.5, 3)
    assert beam.noise_fraction == 0.9
    assert beam.uses_stored_plans  # the benchmark's stored solutions, loaded when first needed
    cfg.plan_stored_fallback = False
    assert not policy_from(cfg, tasks, physics).uses_stored_plans  # none: the fallback is off
    cfg.plan_stored_fallback = True
    cfg.policy, cfg.seed = "random", 11
    random, same_seed = policy_from(cfg, tasks, physics), RandomPolicy(11)
    td = TensorDict({"action_mask": torch.ones(100, dtype=torch.bool)}, batch_size=[])
    assert isinstance(random, RandomPolicy)
    assert [int(random(td)["action"]) for _ in range(10)] == [int(same_seed(td)["action"]) for _ in range(10)]
    cfg.policy = "greedy"
    assert isinstance(policy_from(cfg, tasks, physics), GreedyPolicy)


def test_a_shipped_trained_policy_drives_the_closed_loop_without_training(tmp_path):
    shipped = CONF_DIR.parent / "outputs" / "reference" / "paper_protocol" / "seed0" / "policy.pt"
    cfg = cfg_for("policy=checkpoint", f"checkpoint={shipped}", "tasks.names=[t01_column]", "record=false",
                  "frames=false")  # fmt: skip
    summary = deploy(cfg, tmp_path)
    lines = read_steps(tmp_path)
    assert lines and all(line["task"] == "t01_column" for line in lines)
    assert summary["tasks"]["t01_column"]["trials"] == 1
    assert lines[-1]["outcome"] in ("solved", "collapse", "max_blocks", "dead_end")
