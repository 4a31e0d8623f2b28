"""The real-robot side of the backend seam: place a block, look, report what is there (paper §4.3, §5.2).

:class:`RobotBackend` implements :class:`bbrl.backend.Backend` with a :class:`~robot.drivers.Driver`
(what moves), a :class:`~robot.cameras.Camera` (what sees) and a
:class:`~robot.perception.Perception` (what turns a frame into poses). One
:meth:`~RobotBackend.execute` is the closed loop of paper Fig. 2::

    safety check → pick (retried) → place → retreat → capture → detect → reconcile → Execution

*Reconcile* matches detections to the placed blocks by marker id (block ``k`` of an
episode carries marker ``first_marker_id + k``): a detected block takes its detected
pose (``theta`` unwrapped to the commanded or last-known turn, modulo the shape's
symmetry), a block whose marker was missed keeps its last known pose — the new block its
commanded pose — and is listed in ``info["missed"]``. Collapse detection
(:meth:`robot.safety.Safety.detect_collapse`) sets ``info["collapse"]``; the environment
ends the episode on it. A pick that fails after ``max_pick_retries`` retries, or a
command the safety checks reject, returns ``status="aborted"`` without moving on.

**Dry run.** With a driver that moves nothing (:class:`~robot.drivers.DryRunDriver`,
``moves_blocks = False``) the camera cannot see the new block, so the commanded pose is
reported as observed (``info["observed_source"] == "commanded"``); perception still runs
on the frame when it can, and its result is reported in ``info["detected"]`` only.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from bbrl import geometry as geo
from bbrl.backend import ABORTED, PLACED, Backend, Execution
from bbrl.geometry import Block, Pose
from bbrl.tasks import Task
from robot.cameras import Camera
from robot.drivers import Driver, DriverError, PickError
from robot.perception import Observation, Perception, PerceptionError
from robot.safety import Safety, SafetyError, angle_difference

log = logging.getLogger(__name__)


@contextmanager
def _timed(timings: dict[str, float], phase: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[phase] = timings.get(phase, 0.0) + time.perf_counter() - t0


class RobotBackend(Backend):
    """Places blocks with a robot (or a simulated cell) and reports the assembly the camera sees.

    Args:
        driver: the instantiated :class:`~robot.drivers.Driver`.
        camera: the instantiated :class:`~robot.cameras.Camera` (``None``: nothing is observed,
            every block keeps its commanded pose).
        perception: default: :class:`~robot.perception.Perception` with the camera's marker layout if it has one.
        safety: default :class:`~robot.safety.Safety`.
        frames_dir: save every frame as ``episodeEEEE_stepSS.png`` there (``None``: no files).
        max_pick_retries: pick attempts after the first before the step is aborted.
        first_marker_id: the marker id of an episode's first block (the next ones count up).
        keep_frame: put the frame (ndarray) in ``info["frame"]`` for a recorder, with the observed blocks
            drawn over it (:func:`annotate`; the file in ``frames_dir`` stays raw).
        reachability_mask: remove the candidates without a clear path from the action set before the
            policy chooses (:meth:`admissible`); ``False`` offers them all and only the post-choice check
            aborts (an ablation).
        first_episode: the noise stream the first episode after :meth:`seed` draws: ``k`` gives it the
            stream of episode ``k`` of a run with that seed (:meth:`seed`), so one episode of a seeded
            closed-loop run replays alone (``tasks.names=[t07_twin_towers] env.backend.first_episode=7``:
            t07 as the 7th task of ``tasks=all``).
    """

    def __init__(
        self,
        driver: Driver,
        camera: Camera | None,
        perception: Perception | None = None,
        safety: Safety | None = None,
        frames_dir: str | Path | None = None,
        max_pick_retries: int = 2,
        first_marker_id: int = 0,
        keep_frame: bool = True,
        reachability_mask: bool = True,
        first_episode: int = 1,
    ) -> None:
        if max_pick_retries < 0:
            raise ValueError(f"max_pick_retries must be nonnegative, got {max_pick_retries}")
        if isinstance(first_episode, bool) or not isinstance(first_episode, int) or first_episode < 1:
            raise ValueError(f"env.backend.first_episode must be an integer >= 1, got {first_episode!r}")
        self.first_episode = first_episode
        self.driver = driver
        self.camera = camera
        if perception is None:
            layout = getattr(camera, "layout", None)
            intrinsics = getattr(camera, "intrinsics", None)  # a camera with a lens model: undistort with it
            perception = (
                Perception(layout.marker_size, layout.marker_offset, layout.references, intrinsics=intrinsics)
                if layout
                else Perception(intrinsics=intrinsics)
            )
        self.perception = perception
        self.safety = safety or Safety()
        self.frames_dir = Path(frames_dir) if frames_dir is not None else None
        if self.frames_dir is not None:
            self.frames_dir.mkdir(parents=True, exist_ok=True)
        self.max_pick_retries = int(max_pick_retries)
        self.first_marker_id = int(first_marker_id)
        self.keep_frame = bool(keep_frame)
        self.reachability_mask = bool(reachability_mask)
        if camera is not None:
            camera.attach(driver)
        self._seed: int | None = None  # set by seed(): then every reset reseeds driver and camera
        self._seeded_episodes = 0  # episodes since seed(), which starts the count at first_episode - 1
        self._ids: list[int] = []  # marker ids in placement order
        self._known: dict[int, Block] = {}  # last observed block per marker id
        self._episode = -1
        self._step = 0
        #: The perception result of the last step (``None`` if there was none).
        self.last_observation: Observation | None = None

    # --- Backend API ---------------------------------------------------------------------

    def reset(self, task: Task) -> tuple[Block, ...]:
        """Clear the workspace (a simulated cell empties its world) and return the empty assembly."""
        self.driver.reset()
        self._ids, self._known = [], {}
        self._episode += 1
        self._step = 0
        self.last_observation = None
        if self._seed is not None:  # one noise stream per episode, whatever the episodes before it drew
            self._seeded_episodes += 1
            if self._seeded_episodes > 1:  # the first one draws from the seed itself
                s = int(np.random.SeedSequence([self._seed, self._seeded_episodes]).generate_state(1)[0])
                self._seed_parts(s)
        if self.driver.moves_blocks and self.camera is not None:
            try:
                obs = self.perception.detect(self.camera.capture())
            except PerceptionError as exc:
                log.warning("reset: cannot check that the workspace is empty: %s", exc)
            else:
                if obs.poses:
                    log.warning("reset: block markers %s are visible in the workspace", sorted(obs.poses))
        return ()

    def seed(self, seed: int | None) -> None:
        """Seed the driver (``seed``) and the camera (``seed + 1``); each later :meth:`reset` reseeds both.

        The first episode after a seed draws from ``seed`` itself, episode ``k > 1`` from its own
        stream (derived from ``seed`` and ``k``), so a
        change in one episode (a step aborted, another placement chosen) leaves the noise of the
        others as it was: two variants of a closed-loop run meet the same noise task by task.
        With ``first_episode`` = k the first episode after the seed is counted as episode k.
        """
        self._seed = None if seed is None else int(seed)
        self._seeded_episodes = self.first_episode - 1
        self._seed_parts(seed)

    def _seed_parts(self, seed: int | None) -> None:
        for part, s in ((self.driver, seed), (self.camera, None if seed is None else seed + 1)):
            if part is not None:
                part.seed(s)

    def close(self) -> None:
        self.driver.close()
        if self.camera is not None:
            self.camera.close()

    @property
    def marker_ids(self) -> tuple[int, ...]:
        """Marker ids of the placed blocks, in placement order."""
        return tuple(self._ids)

    def admissible(self, task: Task, blocks: tuple[Block, ...], candidates: tuple[Block, ...]) -> np.ndarray | None:
        """The candidates the robot can reach from ``blocks``: :meth:`robot.safety.Safety.reachable`.

        The held block and the gripper sweep the whole commanded path (via point, descent, approach)
        clear of the observed blocks and the task's obstacles, in one of the approach directions,
        and the block lies in the workspace. The env removes the others before the policy chooses;
        :meth:`execute` repeats the check on the chosen one and aborts the step if it fails.
        ``None`` (all admissible) when ``reachability_mask`` is off.
        """
        if not self.reachability_mask:
            return None
        return self.safety.reachable(candidates, blocks, task.obstacle_polygons)

    def execute(self, task: Task, blocks: tuple[Block, ...], command: Block) -> Execution:
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        marker_id = self.first_marker_id + len(self._ids)
        info: dict[str, object] = {"marker_id": marker_id, "commanded": command.as_dict(), "timings": timings}
        if len(blocks) != len(self._ids):
            log.warning(
                "the environment's assembly has %d blocks, the backend tracks %d; going on from the backend's",
                len(blocks),
                len(self._ids),
            )
        with _timed(timings, "safety"):
            try:
                approach = self.safety.check_command(
                    command, marker_id, self.observed_blocks, self._ids, task.obstacle_polygons
                )
            except SafetyError as exc:
                return self._abort(info, t0, f"safety: {exc}")
        info["approach"] = approach
        with _timed(timings, "pick"):
            attempts, error = self._pick(command.shape, marker_id)
        info["pick_attempts"] = attempts
        if error is not None:
            return self._abort(info, t0, error)
        with _timed(timings, "place"):
            try:
                self.driver.place(command.pose, approach)
            except SafetyError as exc:
                return self._abort(
                    info, t0, f"place refused by the driver (the gripper may still hold the block): {exc}"
                )
            except DriverError as exc:  # a controller state, a RAPID error, a release that failed
                return self._abort(info, t0, f"place failed (the gripper may still hold the block): {exc}")
        with _timed(timings, "retreat"):
            try:
                self.driver.retreat()
            except DriverError as exc:
                return self._abort(info, t0, f"retreat failed after the block was released: {exc}")
        previous = dict(self._known)
        self._ids.append(marker_id)
        self._known[marker_id] = command
        observation = self._observe(info, timings)
        with _timed(timings, "reconcile"):
            execution = self._reconcile(command, marker_id, previous, observation, info)
        timings["total"] = time.perf_counter() - t0
        self._step += 1
        return execution

    # --- steps -------------------------------------------------------------------------

    @property
    def observed_blocks(self) -> tuple[Block, ...]:
        """The last observed assembly, in placement order."""
        return tuple(self._known[i] for i in self._ids)

    def _abort(self, info: dict[str, object], t0: float, reason: str) -> Execution:
        log.error("step aborted: %s", reason)
        info["error"] = reason
        info["collapse"] = False
        info["timings"]["total"] = time.perf_counter() - t0  # type: ignore[index]
        return Execution(self.observed_blocks, None, ABORTED, info)

    def _pick(self, shape: str, marker_id: int) -> tuple[int, str | None]:
        """Pick with retries: ``(attempts, None)`` on success, ``(attempts, reason)`` when giving up."""
        last = ""
        for attempt in range(1, self.max_pick_retries + 2):
            try:
                self.driver.pick(shape, marker_id)
                return attempt, None
            except PickError as exc:
                last = str(exc)
                log.warning("pick attempt %d of %d failed: %s", attempt, self.max_pick_retries + 1, exc)
            except SafetyError as exc:
                return attempt, f"pick refused: {exc}"
        return self.max_pick_retries + 1, f"pick failed after {self.max_pick_retries + 1} attempts: {last}"

    def _observe(self, info: dict[str, object], timings: dict[str, float]) -> Observation | None:
        """Capture, save and detect; records frame, path and perception errors in ``info``."""
        info["frame"], info["frame_path"] = None, None
        if self.camera is None:
            return None
        with _timed(timings, "capture"):
            frame = self.camera.capture()
        if self.keep_frame:
            info["frame"] = frame
        if self.frames_dir is not None:
            path = self.frames_dir / f"episode{max(self._episode, 0):04d}_step{self._step:02d}.png"
            if not cv2.imwrite(str(path), frame):
                log.warning("could not write frame %s", path)
            info["frame_path"] = str(path)
        with _timed(timings, "detect"):
            try:
                observation = self.perception.detect(frame, self._ids)
            except PerceptionError as exc:
                log.error("perception failed; keeping the last known poses: %s", exc)
                info["perception_error"] = str(exc)
                observation = None
        self.last_observation = observation
        return observation

    def _reconcile(
        self,
        command: Block,
        marker_id: int,
        previous: dict[int, Block],
        observation: Observation | None,
        info: dict[str, object],
    ) -> Execution:
        from_camera = self.driver.moves_blocks and observation is not None
        detected = observation.poses if observation is not None else {}
        observed: dict[int, Block] = {}
        for i in self._ids:
            last = self._known[i]
            pose = detected.get(i)
            if from_camera and pose is not None:
                period = geo.SHAPES[last.shape].symmetry_deg
                theta = last.pose.theta + angle_difference(pose.theta, last.pose.theta, period)
                observed[i] = Block(last.shape, Pose(pose.x, pose.z, theta))
            else:
                observed[i] = last
        missed = [i for i in self._ids if i not in detected]
        report = self.safety.detect_collapse(
            previous, observed, missed if from_camera else list(self._ids), commanded={marker_id: command}
        )
        self._known = observed
        executed = observed[marker_id]
        period = geo.SHAPES[command.shape].symmetry_deg
        new_pose = detected.get(marker_id)
        info.update(
            {
                "ids": list(self._ids),
                "detected": None if new_pose is None else {"x": new_pose.x, "z": new_pose.z, "theta": new_pose.theta},
                "observed": executed.as_dict(),
                "observed_source": "camera" if from_camera else "commanded",
                "offset": float(math.hypot(executed.pose.x - command.pose.x, executed.pose.z - command.pose.z)),
                "offset_theta_deg": float(angle_difference(executed.pose.theta, command.pose.theta, period)),
                "residuals": {i: r for i, r in (observation.residuals.items() if observation else ()) if i in observed},
                "missed": missed,
                "moved": sorted(report.moved),
                "displacements": dict(report.moved),
                "collapse": report.collapsed,
                "collapse_reason": report.reason,
                "stable": report.stable,
                "stability_status": report.status,
                "reprojection_error_px": None if observation is None else observation.reprojection_error_px,
                "references": [] if observation is None else list(observation.references),
            }
        )
        if report.collapsed:
            log.warning("collapse after placing marker %d: %s", marker_id, report.reason)
        if info.get("frame") is not None and observation is not None:
            info["frame"] = annotate(info["frame"], observation, observed, missed, report.collapsed)
        blocks = tuple(observed[i] for i in self._ids)
        return Execution(blocks, executed, PLACED, info, collapsed=bool(info.get("collapse", False)))


def annotate(
    frame: np.ndarray, observation: Observation, observed: dict[int, Block], missed: list[int], collapsed: bool
) -> np.ndarray:
    """A copy of ``frame`` (BGR) with the observed blocks drawn over it through the fitted plane → image homography.

    Green: seen where drawn; orange: marker missed, drawn at its last known pose; red: everything after a collapse.
    The frame saved to ``frames_dir`` stays raw, so perception can be run on it again.
    """
    out = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR) if frame.ndim == 2 else frame.copy()
    for i, block in observed.items():
        colour = (40, 40, 230) if collapsed else (0, 160, 255) if i in missed else (60, 200, 60)
        px = observation.calibration.to_image(block.polygon)
        cv2.polylines(out, [np.round(px * 16).astype(np.int32)], True, colour, 2, cv2.LINE_AA, shift=4)
        c = px.mean(0)
        cv2.putText(
            out, str(i), (int(c[0]) + 12, int(c[1]) - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 2, cv2.LINE_AA
        )
    return out
