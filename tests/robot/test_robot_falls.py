"""robot.falls: the replay of a deploy run reproduces its log, and replayed placements fall where statics says."""

import json

from hydra import compose, initialize_config_dir

from bbrl.config import CONF_DIR, register
from bbrl.deploy import deploy
from bbrl.geometry import Block, Pose
from robot.drivers import SimDriver
from robot.falls import _place, analyse_run

register()


def _square_on_square(offset: float, noise_xz: float) -> tuple[SimDriver, Block]:
    driver = SimDriver(noise_xz=0.0, noise_theta_deg=0.0, seed=0)
    driver.pick("square", 0)
    driver.place(Pose(0.0, 0.5, 0.0))
    driver.noise_xz = noise_xz
    return driver, Block("square", Pose(offset, 1.5, 0.0))


def test_an_exact_placement_falls_iff_its_centroid_is_beyond_the_supporting_edge():
    for offset, falls in ((0.3, False), (0.45, False), (0.6, True), (-0.6, True)):
        driver, cmd = _square_on_square(offset, noise_xz=0.0)
        assert _place(driver, cmd, 1, exact=True) is falls, offset


def test_a_placement_on_the_tipping_limit_falls_in_about_half_the_noisy_draws():
    # Centroid exactly above the edge: symmetric noise pushes it outward (falls) or inward (stands) equally often.
    driver, cmd = _square_on_square(0.5, noise_xz=0.025)
    fraction = sum(_place(driver, cmd, 1, seed=k) for k in range(200)) / 200
    assert 0.35 < fraction < 0.65
    # Half a block inside, the same noise never topples it.
    driver, cmd = _square_on_square(0.0, noise_xz=0.025)
    assert not any(_place(driver, cmd, 1, seed=k) for k in range(50))


def test_replaying_a_noisy_closed_loop_run_reproduces_every_logged_step(tmp_path):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("deploy", overrides=[
            "policy=beam", "beam_width=16", "env=robot", "robot=sim", "seed=3", "frames=false", "record=false",
            "tasks.names=[t05_ledge,t10_wall]", "robot.driver.noise_xz=0.04",
            "robot.driver.noise_theta_deg=1.5"])  # fmt: skip
    run_dir = tmp_path / "beam" / "seed3"
    deploy(cfg, run_dir)
    n_logged = sum(1 for line in (run_dir / "steps.jsonl").read_text().splitlines() if '"commanded"' in line)
    r = analyse_run(run_dir, draws=4)
    check = r["replay_check"]
    assert check["steps"] == n_logged > 0
    assert check["moved_mismatches"] == 0 and check["collapse_mismatches"] == 0
    assert check["observed_max_error"] < 0.01
    rows = [json.loads(line) for line in (run_dir / "steps.jsonl").read_text().splitlines()]
    assert len(r["falls"]) == sum(bool(row.get("moved")) for row in rows) >= 1  # this seed drops a block on t05
    assert all(f["replay_fell"] for f in r["falls"])  # here the world itself collapsed, not only the camera's view
    assert all(0.0 <= f["fall_fraction"] <= 1.0 for f in r["falls"])
