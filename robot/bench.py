"""Perception accuracy on synthetic frames: ``python -m robot.bench [--seeds N]``.

Renders the 15 benchmark tasks' known solutions (each block jittered by a seeded random
offset, so poses are not on a grid) with :class:`~robot.cameras.SyntheticCamera` at the
default and at a heavy noise level, detects them with :class:`~robot.perception.Perception`,
and reports position and angle errors against the rendered ground truth.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from bbrl.geometry import Block, Pose
from bbrl.search import load_known_solutions
from robot.cameras import SyntheticCamera
from robot.perception import Perception
from robot.safety import angle_difference
from robot.world import PlacedBlock

#: Camera noise levels: (blur sigma px, sensor noise sigma grey levels).
LEVELS = {"default": (0.8, 3.0), "heavy": (2.0, 12.0)}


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


def measure(blur: float, noise: float, seeds: int = 2) -> Accuracy:
    """Detection errors over ``seeds`` × 15 frames at one noise level."""
    perception = Perception()
    pos, ang, missed, n, seconds, frames = [], [], 0, 0, 0.0, 0
    for seed in range(seeds):
        camera = SyntheticCamera(blur_sigma_px=blur, noise_sigma=noise, seed=seed)
        for scene in scenes(seed):
            frame = camera.render(scene)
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


def main(argv: list[str] | None = None) -> int:
    """Print the perception accuracy table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=2, help="frames per task and level")
    args = ap.parse_args(argv)
    head = ("level", "blur", "noise", "blocks", "missed", "mean", "max", "ang", "angmax", "ms")
    print(f"{head[0]:8s} " + " ".join(f"{h:>{w}s}" for h, w in zip(head[1:], (4, 5, 6, 6, 7, 7, 6, 6, 5), strict=True)))
    for name, (blur, noise) in LEVELS.items():
        a = measure(blur, noise, args.seeds)
        print(
            f"{name:8s} {blur:4.1f} {noise:5.1f} {a.n:6d} {a.missed:6d} {a.mean_position:7.4f} {a.max_position:7.4f} "
            f"{a.mean_angle_deg:6.2f} {a.max_angle_deg:6.2f} {1000 * a.seconds_per_frame:5.1f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
