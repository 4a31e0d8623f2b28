import numpy as np
import pytest

from bbrl.geometry import Block, Pose
from bbrl.tasks import load_known_solutions
from robot.cameras import SyntheticCamera
from robot.markers import DEFAULT_REFERENCES, ReferenceMarker
from robot.perception import Perception, PerceptionError
from robot.safety import angle_difference
from robot.world import PlacedBlock


def _scene(name: str, seed: int, jitter: float = 0.05) -> list[PlacedBlock]:
    """A known solution with every block moved off the grid by a seeded offset: the ground truth."""
    rng = np.random.default_rng(seed)
    out = []
    for i, b in enumerate(load_known_solutions()[name]):
        dx, dz = rng.uniform(-jitter, jitter, 2)
        out.append(
            PlacedBlock(i, Block(b.shape, Pose(b.pose.x + dx, b.pose.z + dz, b.pose.theta + rng.uniform(-3, 3))))
        )
    return out


def _errors(camera: SyntheticCamera, scenes: list[list[PlacedBlock]]) -> tuple[list[float], list[float], int]:
    perception = Perception()
    pos, ang, missed = [], [], 0
    for scene in scenes:
        obs = perception.detect(camera.render(scene), [p.marker_id for p in scene])
        missed += len(obs.missed)
        for p in scene:
            if p.marker_id in obs.poses:
                q, t = obs.poses[p.marker_id], p.block.pose
                pos.append(float(np.hypot(q.x - t.x, q.z - t.z)))
                ang.append(abs(angle_difference(q.theta, t.theta)))
    return pos, ang, missed


SCENES = [("t07_twin_towers", 0), ("t15_aqueduct", 1), ("t03_twin_columns", 2)]


def test_detected_poses_match_the_true_poses_at_default_noise():
    scenes = [_scene(n, s) for n, s in SCENES]
    pos, ang, missed = _errors(SyntheticCamera(seed=0), scenes)
    assert missed == 0
    assert len(pos) == sum(len(scene) for scene in scenes)  # every block measured
    assert np.mean(pos) < 0.01
    assert np.max(pos) < 0.01
    assert np.mean(ang) < 0.3 and np.max(ang) < 1.0


def test_detection_stays_usable_under_heavy_blur_and_noise():
    pos, ang, missed = _errors(
        SyntheticCamera(blur_sigma_px=2.0, noise_sigma=12.0, seed=0), [_scene(n, s) for n, s in SCENES]
    )
    assert missed == 0
    assert np.mean(pos) < 0.01 and np.max(pos) < 0.03
    assert np.mean(ang) < 1.0


def test_occluded_markers_are_reported_missed_and_not_invented():
    scene = _scene("t07_twin_towers", 0)
    obs = Perception().detect(SyntheticCamera(seed=0).render(scene, missed=[2, 5]), [p.marker_id for p in scene])
    assert obs.missed == (2, 5)
    assert set(obs.poses) == {p.marker_id for p in scene} - {2, 5}
    assert obs.unexpected == ()


def test_random_misses_are_seeded():
    scene = _scene("t07_twin_towers", 0)
    a, b = SyntheticCamera(miss_prob=0.3, seed=4), SyntheticCamera(miss_prob=0.3, seed=4)
    a.attach(type("W", (), {"world": scene})())
    b.attach(type("W", (), {"world": scene})())
    misses = []
    for _ in range(3):
        a.capture(), b.capture()
        assert a.last_missed == b.last_missed
        misses.append(a.last_missed)
    assert any(misses)


def test_frame_without_any_marker_raises_a_clear_error():
    blank = np.full((960, 1280), 128, np.uint8)
    perception = Perception()
    assert perception.markers(blank) == {}
    with pytest.raises(PerceptionError, match="only 0 of the reference markers"):
        perception.detect(blank)


def test_homography_falls_back_to_the_stored_calibration_when_references_are_hidden():
    scene = _scene("t01_column", 0)
    camera = SyntheticCamera(seed=0)
    stored = Perception().detect(camera.render(scene)).calibration
    # A camera that sees only one reference marker (the others are "covered").
    hidden = SyntheticCamera(seed=0, references=DEFAULT_REFERENCES[:1])
    perception = Perception(min_references=2, fallback=stored)
    obs = perception.detect(hidden.render(scene), [0, 1])
    truth = {p.marker_id: p.block.pose for p in scene}
    for i, q in obs.poses.items():
        assert np.hypot(q.x - truth[i].x, q.z - truth[i].z) < 0.01


def test_reference_marker_outside_the_frame_is_rejected():
    with pytest.raises(ValueError, match="reference marker 49 .* not 20 px inside"):
        SyntheticCamera(references=[ReferenceMarker(49, 14.0, 2.0)])


LENS = {"k1": -0.15, "k2": 0.1, "p1": 0.0005, "p2": -0.0003}
LENS_SCENES = [("t07_twin_towers", 0), ("t15_aqueduct", 1)]


def _errors_with(perception: Perception, camera: SyntheticCamera, scenes) -> list[float]:
    pos = []
    for scene in scenes:
        obs = perception.detect(camera.render(scene), [p.marker_id for p in scene])
        assert obs.missed == ()
        pos += [float(np.hypot(obs.poses[p.marker_id].x - p.block.pose.x, obs.poses[p.marker_id].z - p.block.pose.z))
                for p in scene]  # fmt: skip
    return pos


def test_lens_distortion_corrected_from_the_intrinsics_restores_pinhole_accuracy(tmp_path):
    camera = SyntheticCamera(**LENS, seed=0)
    scenes = [_scene(n, s) for n, s in LENS_SCENES]
    raw = _errors_with(Perception(), camera, scenes)
    camera.intrinsics.save(tmp_path / "intrinsics.yaml")  # the cell's path: an OpenCV calibration file
    fixed = _errors_with(Perception(intrinsics=str(tmp_path / "intrinsics.yaml")), camera, scenes)
    assert np.mean(raw) > 0.01  # uncorrected, the homography cannot absorb the lens
    assert np.mean(fixed) < 0.002 and np.max(fixed) < 0.005
    assert np.max(fixed) < np.min(raw)


def test_perception_refuses_a_frame_of_another_size_than_the_calibration():
    camera = SyntheticCamera(**LENS, seed=0)
    wrong = SyntheticCamera(width=1024, height=768, focal_px=1120.0, seed=0).render([])
    with pytest.raises(PerceptionError, match="frame is 1024x768 but the intrinsics were calibrated for 1280x960"):
        Perception(intrinsics=camera.intrinsics).detect(wrong)
    with pytest.raises(ValueError, match="perception.intrinsics"):
        Perception(intrinsics={"camera_matrix": [[0, 0, 0], [0, 1, 0], [0, 0, 1]]})
