import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from bbrl import config
from bbrl.assembly import Assembly, Physics
from bbrl.backend import ABORTED, PLACED, Backend
from bbrl.geometry import Block, Pose
from bbrl.stability import ContactModel
from bbrl.tasks import Obstacle, Task, load_known_solutions, task_by_name
from robot.backend import RobotBackend
from robot.cameras import SyntheticCamera
from robot.drivers import DryRunDriver, PickError, SimDriver

ROOT = Path(__file__).resolve().parents[2]
TOL = Physics(contact=ContactModel(tol=0.03, angle_tol_deg=3.0))


def _run(backend, task, commands):
    blocks = backend.reset(task)
    executions = []
    for c in commands:
        ex = backend.execute(task, blocks, c)
        executions.append(ex)
        blocks = ex.blocks
    return executions


def _truth(driver: SimDriver, backend: RobotBackend) -> list[Block]:
    return [driver.true_block(i) for i in backend.marker_ids]


def test_end_to_end_t01_observed_assembly_matches_the_truth_and_stands(tmp_path):
    task = task_by_name("t01")
    driver = SimDriver(noise_xz=0.01, noise_theta_deg=0.5, seed=0)
    backend = RobotBackend(driver, SyntheticCamera(seed=1), frames_dir=tmp_path / "frames")
    assert isinstance(backend, Backend)
    commands = load_known_solutions()["t01_column"]
    executions = _run(backend, task, commands)
    assert [ex.status for ex in executions] == [PLACED] * len(commands)
    observed = executions[-1].blocks
    for seen, true in zip(observed, _truth(driver, backend), strict=True):
        assert seen.shape == true.shape
        assert np.hypot(seen.pose.x - true.pose.x, seen.pose.z - true.pose.z) < 0.01
        assert abs(seen.pose.theta - true.pose.theta) < 1.0  # unwrapped to the commanded turn, not (-180, 180]
    assert Assembly(task, observed).stability(TOL).stable
    for ex, command in zip(executions, commands, strict=True):
        info = ex.info
        assert ex.executed == ex.blocks[-1]
        assert not info["collapse"] and info["missed"] == [] and info["moved"] == []
        true = driver.true_block(info["marker_id"])
        assert info["offset"] == pytest.approx(
            np.hypot(true.pose.x - command.pose.x, true.pose.z - command.pose.z), abs=0.01
        )
        assert set(info["timings"]) >= {"safety", "pick", "place", "retreat", "capture", "detect", "reconcile", "total"}
        assert info["frame"].shape == (960, 1280, 3)
        assert cv2.imread(info["frame_path"]).shape == (960, 1280, 3)
        assert info["reprojection_error_px"] < 1.0 and info["residuals"][info["marker_id"]] < 0.01
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [
        f"episode0000_step{k:02d}.png" for k in range(len(commands))
    ]


def test_pick_failures_are_retried_then_the_step_goes_on():
    class FlakyDriver(SimDriver):
        failures = 2

        def pick(self, shape, marker_id):
            if self.failures:
                self.failures -= 1
                raise PickError("no vacuum")
            super().pick(shape, marker_id)

    task = task_by_name("t01")
    driver = FlakyDriver(seed=0)
    ex = _run(RobotBackend(driver, SyntheticCamera(seed=1), max_pick_retries=2), task, [Block("square", Pose(0, 0.5))])[
        0
    ]
    assert ex.status == PLACED and ex.info["pick_attempts"] == 3
    assert len(driver.world) == 1


def test_pick_that_keeps_failing_aborts_without_crashing_or_placing():
    task = task_by_name("t01")
    driver = SimDriver(pick_failure_prob=1.0, seed=0)
    backend = RobotBackend(driver, SyntheticCamera(seed=1), max_pick_retries=2)
    first = _run(backend, task, [Block("square", Pose(0, 0.5))])[0]
    assert first.status == ABORTED and first.executed is None and first.blocks == ()
    assert first.info["pick_attempts"] == 3 and "after 3 attempts" in first.info["error"]
    assert driver.world == ()
    driver.pick_failure_prob = 0.0  # the next step works again
    assert backend.execute(task, (), Block("square", Pose(0, 0.5))).status == PLACED


def test_command_rejected_by_safety_aborts_before_the_robot_moves():
    driver = DryRunDriver()
    backend = RobotBackend(driver, None)
    backend.reset(task_by_name("t01"))
    ex = backend.execute(task_by_name("t01"), (), Block("square", Pose(6.0, 0.5)))
    assert ex.status == ABORTED and "outside the workspace" in ex.info["error"]
    assert [c["command"] for c in driver.commands] == ["reset"]


def test_missed_marker_keeps_its_last_known_pose_and_is_flagged():
    class OccludingCamera(SyntheticCamera):
        hide: tuple[int, ...] = ()

        def capture(self):
            return self.render(self._world(), self.hide)

    task = task_by_name("t01")
    camera = OccludingCamera(seed=1)
    backend = RobotBackend(SimDriver(seed=0), camera)
    first = _run(backend, task, [Block("square", Pose(0.0, 0.5))])[0]
    camera.hide = (0,)
    second = backend.execute(task, first.blocks, Block("square", Pose(0.0, 1.5)))
    assert second.info["missed"] == [0]
    assert second.blocks[0] == first.blocks[0]  # exactly the last observation
    assert not second.info["collapse"]
    camera.hide = (1,)
    third = backend.execute(task, second.blocks, Block("square", Pose(0.0, 2.5)))
    assert third.info["missed"] == [1] and third.blocks[1] == second.blocks[1]


def test_new_block_that_falls_off_is_reported_as_a_collapse():
    task = task_by_name("t01")
    driver = SimDriver(noise_xz=0.0, noise_theta_deg=0.0)
    executions = _run(
        RobotBackend(driver, SyntheticCamera(seed=1)),
        task,
        [Block("square", Pose(0, 0.5)), Block("square", Pose(0.7, 1.5))],
    )
    ex = executions[-1]
    assert driver.fallen == (1,)
    assert ex.status == PLACED and ex.info["collapse"] and ex.info["moved"] == [1]
    true = driver.true_block(1)
    assert np.hypot(ex.executed.pose.x - true.pose.x, ex.executed.pose.z - true.pose.z) < 0.01  # seen where it fell


def test_dry_run_walks_a_whole_episode_reporting_the_commanded_poses():
    task = task_by_name("t02")
    commands = load_known_solutions()["t02_tower"]
    driver = DryRunDriver()
    executions = _run(RobotBackend(driver, SyntheticCamera(seed=1)), task, commands)
    assert all(ex.status == PLACED and ex.info["observed_source"] == "commanded" for ex in executions)
    assert executions[-1].blocks == tuple(commands)
    assert not any(ex.info["collapse"] for ex in executions)
    assert [c["command"] for c in driver.commands] == ["reset"] + ["pick", "place", "retreat"] * len(commands)


def _compose(robot: str, *overrides: str):
    config.register()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="deploy", overrides=[f"robot={robot}", *overrides])


@pytest.mark.parametrize("robot", ["sim", "dry_run", "rws"])
def test_hydra_configs_instantiate_the_backend_from_plain_arguments(robot, monkeypatch):
    monkeypatch.setenv("BBRL_RWS_HOST", "127.0.0.1")
    monkeypatch.setenv("BBRL_RWS_USER", "nobody")
    monkeypatch.setenv("BBRL_RWS_PASSWORD", "unused")
    cfg = _compose(robot)
    assert cfg.env.name == "robot" and cfg.env.physics.tol == 0.10
    backend = instantiate(cfg.env.backend)
    assert isinstance(backend, RobotBackend)
    contact = backend.safety.contact  # the env's three tolerances reach the safety checks, each its own
    assert (contact.tol, contact.max_penetration, contact.min_clearance) == (0.10, 0.06, 0.03)
    env_contact = config.physics_from(cfg.env.physics).contact  # and the env's feasible set
    assert (env_contact.tol, env_contact.max_penetration, env_contact.min_clearance) == (0.10, 0.06, 0.03)
    assert backend.safety.contact.mu == cfg.env.physics.mu
    if robot == "rws":
        assert backend.driver.live is False
        assert "live: false" in (ROOT / "conf/robot/rws.yaml").read_text()
        return
    ex = _run(backend, task_by_name("t01"), [Block("square", Pose(0.0, 0.5))])[0]
    assert ex.status == PLACED


def test_bbrl_never_imports_robot():
    for path in (ROOT / "bbrl").rglob("*.py"):
        assert not re.search(r"^\s*(from|import)\s+robot\b", path.read_text(), re.M), path


def test_recorder_frame_shows_the_observed_blocks_where_the_camera_sees_them_and_the_saved_frame_stays_raw(tmp_path):
    task = task_by_name("t01")
    driver = SimDriver(seed=0)
    camera = SyntheticCamera(seed=1)
    backend = RobotBackend(driver, camera, frames_dir=tmp_path)
    ex = _run(backend, task, [Block("square", Pose(0.0, 0.5))])[0]
    raw = cv2.imread(ex.info["frame_path"])
    shown = ex.info["frame"]
    assert raw.shape == shown.shape
    true_px = camera.plane_to_image  # the camera's true homography, not the one perception fitted
    corners = cv2.perspectiveTransform(driver.true_block(0).polygon.reshape(-1, 1, 2), true_px)[:, 0]
    for a, b in zip(corners, np.roll(corners, -1, 0), strict=True):
        x, y = np.round((a + b) / 2).astype(int)  # the middle of each edge of the block's outline
        blue, green, red = (int(c) for c in shown[y, x])
        assert green > 150 and blue < 130 and red < 130, (x, y, shown[y, x])
        assert not (raw[y, x].astype(int) - shown[y, x].astype(int) == 0).all()
    # Away from the outline the recorder's frame is the raw frame.
    mask = np.zeros(raw.shape[:2], np.uint8)
    cv2.polylines(mask, [np.round(corners).astype(np.int32)], True, 255, 12)
    cv2.rectangle(mask, tuple(np.round(corners.min(0)).astype(int)), tuple(np.round(corners.max(0) + 40).astype(int)),
                  255, -1)  # fmt: skip
    assert (raw[mask == 0] == shown[mask == 0]).all()


# An obstacle x -0.5..0.5, z 5.5..6.5 over the floor: a square on the floor at x = 0 cannot be
# lowered past it from the via point (every approach direction leaves the descent at least 0.134
# inside its column; tests/robot/test_robot_safety.py), the squares at x = +-0.5 come in at -+30 deg.
UNDER = Task("under_a_beam", ((3.0, 0.5),), (Obstacle(0.0, 6.0, 1.0),), ("square",), 3)


def test_an_unreachable_placement_is_not_in_the_robot_envs_action_mask():
    cfg = _compose("sim")
    env = config.env_from(cfg, tasks=[UNDER])
    td = env.reset()
    n = int(td["action_mask"].sum())
    xs = sorted(round(float(x), 6) for x in td["candidate_params"][:n, 1])
    # the floor grid x = -4.5, -4, ..., 4.5 (19 squares, all feasible), less the one under the obstacle
    assert xs == [x for x in np.arange(-4.5, 4.51, 0.5).round(6).tolist() if x != 0.0]
    assert not td["action_mask"][n:].any()


def test_the_post_choice_check_still_aborts_an_unreachable_command():
    cfg = _compose("sim")
    backend = config.backend_from(cfg)
    backend.reset(UNDER)
    ex = backend.execute(UNDER, (), Block("square", Pose(0.0, 0.5)))
    assert ex.status == ABORTED and "obstacle 0 hit by the held block" in ex.info["error"]
    pair = (Block("square", Pose(0.0, 0.5)), Block("square", Pose(0.5, 0.5)))
    assert backend.admissible(UNDER, (), pair).tolist() == [False, True]


def test_with_the_reachability_mask_off_every_candidate_is_offered():
    backend = config.backend_from(_compose("sim"), reachability_mask=False)
    assert backend.admissible(UNDER, (), (Block("square", Pose(0.0, 0.5)),)) is None


def test_an_episodes_placement_noise_does_not_depend_on_the_episodes_before_it():
    task = task_by_name("t01")
    first = [Block("square", Pose(0.0, 0.5)), Block("square", Pose(0.0, 1.5))]
    second = [Block("square", Pose(2.0, 0.5))]

    def released(episodes):
        driver = SimDriver(noise_xz=0.05, noise_theta_deg=1.0)
        backend = RobotBackend(driver, None)
        backend.seed(7)
        for commands in episodes:
            _run(backend, task, commands)
        return driver.last_released

    # the second episode after a two-block first one, after a one-block one, and after none
    a = released([first, second])
    b = released([first[:1], second])
    c = released([[], second])
    assert a == b == c
    assert released([second]) != a  # the first episode after the seed draws from another stream


def test_the_abb_cell_moves_along_the_path_the_safety_check_sweeps():
    rws = OmegaConf.load(ROOT / "conf/robot/rws.yaml").driver
    safety = OmegaConf.load(ROOT / "conf/env/robot.yaml").backend.safety
    assert rws.via_z == safety.via_z
    assert rws.block_size_mm == safety.gripper.block_size_mm


def test_first_episode_k_replays_the_noise_of_episode_k_alone():
    task = task_by_name("t01")
    commands = [Block("square", Pose(0.0, 0.5)), Block("square", Pose(0.0, 1.5))]

    def released(n_episodes, first_episode=1):
        driver = SimDriver(noise_xz=0.05, noise_theta_deg=1.0)
        backend = RobotBackend(driver, None, first_episode=first_episode)
        backend.seed(7)
        for _ in range(n_episodes):
            _run(backend, task, commands)
        return driver.last_released

    third = released(3)
    assert released(1, first_episode=3) == third  # episode 3 of the run, alone
    assert released(1, first_episode=2) != third and released(1) != third
    with pytest.raises(ValueError, match="env.backend.first_episode must be an integer >= 1, got 0"):
        RobotBackend(SimDriver(), None, first_episode=0)
    assert config.backend_from(_compose("sim", "env.backend.first_episode=7")).first_episode == 7  # the CLI key
