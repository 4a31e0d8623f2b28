"""Perception accuracy on synthetic frames: ``python -m robot.bench [noise|lens] [--seeds N]``.

Renders the 15 benchmark tasks' known solutions (each block jittered by a seeded random
offset, so poses are not on a grid) with :class:`~robot.cameras.SyntheticCamera`, detects
them with :class:`~robot.perception.Perception`, and reports position and angle errors
against the rendered ground truth.

* ``noise`` (default): an ideal pinhole camera at the default and at a heavy noise level.
  The renderer and the detector then share the planar pinhole model, so this measures
  consistency (corner localisation under blur and noise), not accuracy on a real cell.
* ``lens``: the default noise level through a lens with distortion :data:`LENS`, without
  and with the correction (:class:`~robot.calibration.CameraIntrinsics` given to
  perception), and with block faces out of the calibrated plane by a seeded per-block
  depth of standard deviation :data:`DEPTHS` (block units), which no 2D correction removes.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from bbrl.geometry import Block, Pose
from bbrl.tasks import load_known_solutions
from robot.cameras import SyntheticCamera
from robot.perception import Perception
from robot.safety import angle_difference
from robot.world import PlacedBlock

#: Camera noise levels: (blur sigma px, sensor noise sigma grey levels).
LEVELS = {"default": (0.8, 3.0), "heavy": (2.0, 12.0)}
#: The lens of the ``lens`` benchmark: barrel distortion moving the frame's corners by about 30 px.
LENS = {"k1": -0.15, "k2": 0.1, "p1": 0.0005, "p2": -0.0003}
#: Per-block face depths (standard deviation, block units; 0.02 block = 1 mm for 50 mm blocks).
DEPTHS = (0.02, 0.05)


@dataclass(frozen=True)
class Accuracy:
    """Errors of detected against true block poses over many frames."""

    n: int
    missed: int
    mean_position: float
    max_position: float
    mean_angle_deg: float
    max_angle_deg: float
    seconds_per_frame: float


def scenes(seed: int, jitter: float = 0.05) -> list[list[PlacedBlock]]:
    """The known solutions, every block moved by a uniform offset of up to ``jitter`` (and 2° turn)."""
    rng = np.random.default_rng(seed)
    out = []
    for blocks in load_known_solutions().values():
        scene = []
        for i, b in enumerate(blocks):
            dx, dz = rng.uniform(-jitter, jitter, 2)
            p = b.pose
            scene.append(PlacedBlock(i, Block(b.shape, Pose(p.x + dx, p.z + dz, p.theta + rng.uniform(-2, 2)))))
        out.append(scene)
    return out


def measure(
    blur: float, noise: float, seeds: int = 2, camera: dict[str, float] | None = None, correct: bool = False
) -> Accuracy:
    """Detection errors over ``seeds`` × 15 frames at one noise level.

    ``camera`` adds :class:`SyntheticCamera` arguments (lens distortion, face depths);
    ``correct`` gives perception the camera's true intrinsics.
    """
    pos, ang, missed, n, seconds, frames = [], [], 0, 0, 0.0, 0
    for seed in range(seeds):
        cam = SyntheticCamera(blur_sigma_px=blur, noise_sigma=noise, seed=seed, **(camera or {}))
        perception = Perception(intrinsics=cam.intrinsics if correct else None)
        for scene in scenes(seed):
            frame = cam.render(scene)
            t0 = time.perf_counter()
            obs = perception.detect(frame, [p.marker_id for p in scene])
            seconds += time.perf_counter() - t0
            frames += 1
            missed += len(obs.missed)
            for p in scene:
                n += 1
                if p.marker_id in obs.poses:
                    q, t = obs.poses[p.marker_id], p.block.pose
                    pos.append(float(np.hypot(q.x - t.x, q.z - t.z)))
                    ang.append(abs(angle_difference(q.theta, t.theta)))
    return Accuracy(
        n, missed, float(np.mean(pos)), float(np.max(pos)), float(np.mean(ang)), float(np.max(ang)), seconds / frames
    )


def lens_rows() -> list[tuple[str, dict[str, float], bool]]:
    """The ``lens`` benchmark's variants: (label, camera arguments, corrected)."""
    rows: list[tuple[str, dict[str, float], bool]] = [("pinhole", {}, False)]
    rows += [("lens", dict(LENS), False), ("lens", dict(LENS), True)]
    for sigma in DEPTHS:
        rows += [(f"lens+depth{sigma:g}", {**LENS, "face_depth_sigma": sigma}, c) for c in (False, True)]
    return rows


def _row(name: str, a: Accuracy, extra: str) -> str:
    return (
        f"{name:18s} {extra} {a.n:6d} {a.missed:6d} {a.mean_position:7.4f} {a.max_position:7.4f} "
        f"{a.mean_angle_deg:6.2f} {a.max_angle_deg:6.2f} {1000 * a.seconds_per_frame:5.1f}"
    )


def main(argv: list[str] | None = None) -> int:
    """Print the perception accuracy table (errors in block units and degrees)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("which", nargs="?", choices=("noise", "lens"), default="noise", help="which table")
    ap.add_argument("--seeds", type=int, default=2, help="frames per task and variant")
    args = ap.parse_args(argv)
    tail = " ".join(f"{h:>{w}s}" for h, w in zip(("blocks", "missed", "mean", "max", "ang", "angmax", "ms"),
                                                 (6, 6, 7, 7, 6, 6, 5), strict=True))  # fmt: skip
    if args.which == "noise":
        print(f"{'level':18s} {'blur':>4s} {'noise':>5s} {tail}")
        for name, (blur, noise) in LEVELS.items():
            print(_row(name, measure(blur, noise, args.seeds), f"{blur:4.1f} {noise:5.1f}"))
        return 0
    blur, noise = LEVELS["default"]
    print(f"lens {LENS}, blur {blur} px, noise {noise}; depth: per-block face depth sigma (block units)")
    print(f"{'camera':18s} {'corrected':>9s} {tail}")
    for name, camera, correct in lens_rows():
        print(_row(name, measure(blur, noise, args.seeds, camera, correct), f"{'yes' if correct else 'no':>9s}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
