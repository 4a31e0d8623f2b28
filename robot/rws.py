"""The ABB CRB 15000 over Robot Web Services 2.0 (OmniCore, RobotWare 7) (paper §4.3).

RWS has no motion command: motion runs in the RAPID module ``robot/rapid/BBRL.mod``, and
Python writes its PERS variables and polls a done flag. One command is::

    write parameters (pTarget, pApproach, nShape, nMarker)   POST …/symbol/RAPID/T_ROB1/BBRL/<var>/data
    write bDone := FALSE, then nCmd := <code>                   ?mastership=implicit, body value=…
    poll bDone until TRUE (GET …/data), read nStatus          RAPID resets nCmd to 0 and sets bDone

On a timeout the driver stops RAPID execution (``POST /rw/rapid/execution/stop``) and
raises :class:`RwsTimeout`. The HTTP side (session, basic auth, RWS 2.0 headers,
self-signed certificate) is :mod:`robot.rws_client`.

Connection settings come from the environment, never from committed files:
``BBRL_RWS_HOST``, ``BBRL_RWS_USER``, ``BBRL_RWS_PASSWORD`` (required),
``BBRL_RWS_PORT`` (default 443), ``BBRL_RWS_SCHEME`` (default https), ``BBRL_RWS_VERIFY``
(a CA bundle path, or 0/1), ``BBRL_WORK_OBJECT`` (the calibrated work-object JSON).

Targets are sent in the task work object ``wobjTask`` (mm), whose user frame Python
writes from the calibration (:class:`robot.calibration.WorkObject`), so the controller
and Python agree on the task → base transform; the base-frame position is computed here
too, for the optional reach box.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bbrl import geometry as geo
from bbrl.geometry import Pose
from robot.calibration import WorkObject, quaternion_multiply
from robot.drivers import Driver, DriverError, PickError
from robot.rws_client import RwsClient, RwsConfig, RwsError, RwsTimeout, format_pos, format_robtarget
from robot.safety import Safety, SafetyError

log = logging.getLogger(__name__)

__all__ = ["RwsConfig", "RwsDriver", "RwsError", "RwsTimeout", "format_robtarget"]

# Keep in sync with robot/rapid/BBRL.mod (tests/robot/test_robot_rws.py checks it).
CMD_PICK, CMD_PLACE, CMD_RETREAT, CMD_HOME = 1, 2, 3, 4
STATUS_OK, STATUS_PICK_FAILED, STATUS_ERROR = 0, 1, 2
SHAPE_CODES = {"square": 1, "trapezoid": 2}
#: The RAPID PERS symbols Python reads or writes, with their RAPID types.
SYMBOLS = {
    "nCmd": "num",
    "bDone": "bool",
    "nStatus": "num",
    "nShape": "num",
    "nMarker": "num",
    "pTarget": "robtarget",
    "pApproach": "pos",
    "wobjTask": "wobjdata",
}


def _parse_bool(text: str) -> bool:
    return text.strip().upper() == "TRUE"


class RwsDriver(Driver):
    r"""The robot arm: writes commands to the RAPID module ``BBRL`` and waits for them to finish.

    Dry-run is the default: without ``live=True`` every motion raises :class:`SafetyError`
    before any request is sent.

    Args:
        host, port, user, password, scheme, verify: connection (default: ``BBRL_RWS_*`` environment variables).
        live: allow motion. Leave False in committed configs; pass ``robot.driver.live=true`` to move.
        task, module: the RAPID task and module names.
        work_object: the calibrated task frame (a :class:`WorkObject` or the path of its JSON;
            default ``BBRL_WORK_OBJECT``); required when live.
        block_size_mm: side of the unit square in mm, when no work object file is given.
        tool_orientation: tool orientation ``(w, x, y, z)`` in the work object for ``theta = 0``
            (default: tool z pointing from behind the faces toward the camera, so ``theta`` is a
            rotation about the tool z axis).
        confdata: the robtarget's ``[cf1, cf4, cf6, cfx]`` (the module moves with ``ConfL\Off``).
        command_timeout_s: how long one command may take before RAPID is stopped.
        poll_interval_s: interval between reads of the done flag.
        request_timeout_s: timeout of one HTTP request.
        safety: limits checked again before each place (default :class:`Safety`).
        base_box_mm: optional ``((xmin, xmax), (ymin, ymax), (zmin, zmax))`` reach box in the base frame.
        write_work_object: write ``wobjTask`` from the calibration before the first command.
    """

    def __init__(
        self,
        host: str | None = None,
        port: int | None = None,
        user: str | None = None,
        password: str | None = None,
        scheme: str | None = None,
        verify: bool | str | None = None,
        live: bool = False,
        task: str = "T_ROB1",
        module: str = "BBRL",
        work_object: WorkObject | str | Path | None = None,
        block_size_mm: float = 50.0,
        tool_orientation: Sequence[float] = (0.7071068, 0.7071068, 0.0, 0.0),
        confdata: Sequence[int] = (0, 0, 0, 0),
        command_timeout_s: float = 60.0,
        poll_interval_s: float = 0.05,
        request_timeout_s: float = 5.0,
        safety: Safety | None = None,
        base_box_mm: Sequence[Sequence[float]] | None = None,
        write_work_object: bool = True,
    ) -> None:
        self.config = RwsConfig.resolve(host, port, user, password, scheme, verify)
        self.live = bool(live)
        self.client = RwsClient(self.config, task, module, request_timeout_s)
        self.work_object = self._work_object(work_object, float(block_size_mm))
        self.tool_orientation = np.asarray(tool_orientation, np.float64) / np.linalg.norm(tool_orientation)
        self.confdata = tuple(int(c) for c in confdata)
        self.command_timeout_s = float(command_timeout_s)
        self.poll_interval_s = float(poll_interval_s)
        self.safety = safety or Safety()
        self.base_box_mm = None if base_box_mm is None else np.asarray(base_box_mm, np.float64).reshape(3, 2)
        self.write_work_object = bool(write_work_object)
        self._ready = False
        self._held: str | None = None

    def _work_object(self, work_object: WorkObject | str | Path | None, block_size_mm: float) -> WorkObject:
        source = work_object if work_object is not None else os.environ.get("BBRL_WORK_OBJECT")
        if isinstance(source, WorkObject):
            return source
        if source:
            return WorkObject.load(source)
        if self.live:
            raise RwsError(
                "a live RwsDriver needs the calibrated work object: pass work_object=PATH or set BBRL_WORK_OBJECT "
                "(see robot/README.md, 'Calibration')"
            )
        log.warning("RwsDriver: no work object given; using the identity (the driver is not live)")
        return WorkObject.identity(block_size_mm)

    # --- conversions -------------------------------------------------------------------

    def tool_quaternion(self, shape: str, theta_deg: float) -> np.ndarray:
        """Tool orientation in the work object for a block turned by ``theta`` (about ``-y``: CCW to the camera)."""
        period = geo.SHAPES[shape].symmetry_deg
        theta = (theta_deg + period / 2.0) % period - period / 2.0  # the smallest equivalent wrist turn
        half = math.radians(theta) / 2.0
        return quaternion_multiply((math.cos(half), 0.0, -math.sin(half), 0.0), self.tool_orientation)

    def robtarget(self, shape: str, pose: Pose) -> str:
        """The RAPID robtarget (in ``wobjTask``, mm) of a block centroid at a task pose."""
        position = self.work_object.wobj_mm([[pose.x, pose.z]])[0]
        return format_robtarget(position, self.tool_quaternion(shape, pose.theta), self.confdata)

    def _check_reach(self, points_xz: np.ndarray) -> None:
        if self.base_box_mm is None:
            return
        base = self.work_object.to_base(points_xz)
        lo, hi = self.base_box_mm[:, 0], self.base_box_mm[:, 1]
        bad = (base < lo) | (base > hi)
        if bad.any():
            raise SafetyError(
                f"place: robot-base positions {np.round(base, 1).tolist()} mm leave "
                f"base_box_mm {self.base_box_mm.tolist()}"
            )

    # --- commands ------------------------------------------------------------------------

    def _require_live(self, command: str) -> None:
        if not self.live:
            raise SafetyError(
                f"{command}: RwsDriver is not live, so it sends no motion; set live=True "
                "(robot.driver.live=true) once the cell is checked (robot/README.md, 'Going live')"
            )

    def _prepare(self) -> None:
        if self._ready:
            return
        state = self.client.execution_state()
        if state is not None and state != "running":
            raise RwsError(
                f"RAPID execution is {state!r}: load BBRL.mod, set the program pointer to main and start it (auto mode)"
            )
        if self.write_work_object:
            self.client.write("wobjTask", self.work_object.rapid_wobjdata())
        self._ready = True

    def _command(self, code: int, name: str, **values: str) -> int:
        self._prepare()
        for symbol, value in values.items():
            self.client.write(symbol, value)
        self.client.write("bDone", "FALSE")
        self.client.write("nCmd", str(code))
        self._wait_done(name)
        status = int(float(self.client.read("nStatus")))
        if status == STATUS_ERROR:
            raise RwsError(f"{name}: RAPID reported an error (nStatus={status}); see the controller's event log")
        return status

    def _wait_done(self, name: str) -> None:
        deadline = time.monotonic() + self.command_timeout_s
        while not _parse_bool(self.client.read("bDone")):
            if time.monotonic() >= deadline:
                self._ready = False  # the next command checks that RAPID runs again before it writes anything
                try:
                    self.client.stop()
                    what = "RAPID execution was stopped"
                except RwsError as exc:
                    what = f"stopping RAPID execution FAILED ({exc}): use the emergency stop"
                raise RwsTimeout(
                    f"{name}: the controller did not set bDone within {self.command_timeout_s:g} s; {what}. "
                    "Check the cell before restarting."
                )
            time.sleep(self.poll_interval_s)

    def pick(self, shape: str, marker_id: int) -> None:
        self._require_live("pick")
        self.safety.check_pick(shape, int(marker_id))
        status = self._command(CMD_PICK, "pick", nShape=str(SHAPE_CODES[shape]), nMarker=str(int(marker_id)))
        if status == STATUS_PICK_FAILED:
            raise PickError(f"pick: no vacuum on the {shape} with marker {marker_id} (nStatus={status})")
        self._held = shape

    def place(self, pose: Pose, approach: tuple[float, float] | None = None) -> None:
        self._require_live("place")
        if self._held is None:
            raise DriverError("place: the gripper holds no block (call pick first)")
        self.safety.check_pose(self._held, pose)
        offset = approach if approach is not None else self.safety.approach_offset(0.0)
        self._check_reach(np.array([[pose.x, pose.z], [pose.x + offset[0], pose.z + offset[1]]]))
        bs = self.work_object.block_size_mm
        self._command(
            CMD_PLACE,
            "place",
            pTarget=self.robtarget(self._held, pose),
            pApproach=format_pos((offset[0] * bs, 0.0, offset[1] * bs)),
        )
        self._held = None

    def retreat(self) -> None:
        self._require_live("retreat")
        self._command(CMD_RETREAT, "retreat")

    def home(self) -> None:
        self._require_live("home")
        self._command(CMD_HOME, "home")

    def reset(self) -> None:
        log.warning("RwsDriver.reset: the operator must clear the workspace before the next episode")
        if self.live:
            self.home()

    def close(self) -> None:
        self.client.close()
