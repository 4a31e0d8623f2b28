import base64
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bbrl.geometry import Pose
from robot import rws
from robot.calibration import WorkObject
from robot.drivers import PickError
from robot.rws import RwsDriver, RwsError, RwsTimeout
from robot.safety import SafetyError

MODULE = Path(rws.__file__).parent / "rapid" / "BBRL.mod"
ROBTARGET = re.compile(
    r"^\[\[(?P<pos>[^\]]+)\],\[(?P<quat>[^\]]+)\],\[(?P<conf>-?\d+,-?\d+,-?\d+,-?\d+)\],\[9E9,9E9,9E9,9E9,9E9,9E9\]\]$"
)


def _driver(conn, **kw):
    return RwsDriver(**conn, live=True, work_object=WorkObject.identity(50.0), poll_interval_s=0.01, **kw)


def test_every_request_carries_rws2_headers_and_basic_auth(fake_rws):
    ctrl, conn = fake_rws
    d = _driver(conn)
    d.pick("square", 3)
    d.close()
    auth = "Basic " + base64.b64encode(f"{conn['user']}:{conn['password']}".encode()).decode()
    assert ctrl.requests
    for r in ctrl.requests:
        assert r.headers["Accept"] == "application/hal+json;v=2.0"
        assert r.headers["Authorization"] == auth
        if r.method == "POST":
            assert r.headers["Content-Type"] == "application/x-www-form-urlencoded;v=2.0"
    writes = [r for r in ctrl.requests if r.method == "POST" and r.path.startswith("/rw/rapid/symbol/")]
    assert writes and all(r.query == {"mastership": ["implicit"]} for r in writes)
    assert all(r.path.startswith("/rw/rapid/symbol/RAPID/T_ROB1/BBRL/") and r.path.endswith("/data") for r in writes)


def test_command_writes_parameters_then_clears_done_then_sets_command(fake_rws):
    ctrl, conn = fake_rws
    _driver(conn).pick("trapezoid", 7)
    names = [n for n, _ in ctrl.symbol_writes()]
    assert names == ["wobjTask", "nShape", "nMarker", "bDone", "nCmd"]
    values = dict(ctrl.symbol_writes())
    assert values["nShape"] == "2" and values["nMarker"] == "7" and values["bDone"] == "FALSE"
    assert ctrl.commands == [rws.CMD_PICK]
    # The done flag was polled after the command was issued.
    last_cmd = max(i for i, r in enumerate(ctrl.requests) if r.path.endswith("/nCmd/data"))
    assert any(r.method == "GET" and r.path.endswith("/bDone/data") for r in ctrl.requests[last_cmd:])


def test_place_sends_a_robtarget_in_mm_with_the_block_rotated_about_the_camera_axis(fake_rws):
    ctrl, conn = fake_rws
    d = _driver(conn)
    d.pick("trapezoid", 0)
    d.place(Pose(1.0, 2.0, 90.0), approach=(0.0, 1.0))
    values = dict(ctrl.symbol_writes())
    m = ROBTARGET.match(values["pTarget"])
    assert m, values["pTarget"]
    np.testing.assert_allclose([float(v) for v in m["pos"].split(",")], [50.0, 0.0, 100.0], atol=1e-3)
    w, x, y, z = (float(v) for v in m["quat"].split(","))
    rot = Rotation.from_quat([x, y, z, w]).as_matrix()  # scipy: scalar last
    # Tool z points from behind the faces toward the camera; tool x turns with the block (CCW seen by the camera).
    np.testing.assert_allclose(rot[:, 2], [0.0, -1.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(rot[:, 0], [0.0, 0.0, 1.0], atol=1e-5)  # x axis turned by 90° in the x-z plane
    assert values["pApproach"] == "[0,0,50]"
    assert ctrl.commands == [rws.CMD_PICK, rws.CMD_PLACE]


def test_work_object_from_calibration_is_written_as_wobjdata(fake_rws):
    ctrl, conn = fake_rws
    r = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    wobj = WorkObject(r, np.array([400.0, -100.0, 20.0]), 50.0)
    d = RwsDriver(**conn, live=True, work_object=wobj, poll_interval_s=0.01)
    d.home()
    value = dict(ctrl.symbol_writes())["wobjTask"]
    nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", value)]
    assert value.startswith('[FALSE,TRUE,"",[[') and value.endswith("[[0,0,0],[1,0,0,0]]]")
    np.testing.assert_allclose(nums[:3], [400.0, -100.0, 20.0])
    np.testing.assert_allclose(np.abs(nums[3:7]), [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-6)


def test_pick_failure_status_raises_pick_error(fake_rws):
    ctrl, conn = fake_rws
    ctrl.pick_status = rws.STATUS_PICK_FAILED
    with pytest.raises(PickError, match="no vacuum"):
        _driver(conn).pick("square", 1)


def test_timeout_stops_rapid_and_raises(fake_rws):
    ctrl, conn = fake_rws
    ctrl.auto_done = False  # the controller never sets bDone
    d = _driver(conn, command_timeout_s=0.3)
    with pytest.raises(RwsTimeout, match="did not set bDone within 0.3 s; RAPID execution was stopped"):
        d.home()
    assert ctrl.stopped
    stop = [r for r in ctrl.requests if r.path == "/rw/rapid/execution/stop"]
    assert len(stop) == 1 and stop[0].form == {"stopmode": ["stop"], "usetsp": ["normal"]}


def test_after_a_timeout_the_next_command_fails_fast_while_rapid_is_stopped(fake_rws):
    ctrl, conn = fake_rws
    ctrl.auto_done = False
    d = _driver(conn, command_timeout_s=0.3)
    with pytest.raises(RwsTimeout):
        d.home()
    n_requests = len(ctrl.requests)
    with pytest.raises(RwsError, match="RAPID execution is 'stopped'"):
        d.home()  # without the check it would write nCmd to a stopped program and wait out another timeout
    assert [r.path for r in ctrl.requests[n_requests:]] == ["/rw/rapid/execution"]


def test_driver_that_is_not_live_refuses_to_move_and_sends_nothing(fake_rws):
    ctrl, conn = fake_rws
    d = RwsDriver(**conn)  # live defaults to False
    for call in (lambda: d.pick("square", 0), lambda: d.place(Pose(0, 0.5)), d.retreat, d.home):
        with pytest.raises(SafetyError, match="not live"):
            call()
    assert ctrl.requests == []


def test_wrong_password_gives_a_clear_error(fake_rws):
    _, conn = fake_rws
    d = RwsDriver(**{**conn, "password": "wrong"}, live=True, work_object=WorkObject.identity())
    with pytest.raises(RwsError, match="HTTP 401"):
        d.home()


def test_missing_connection_settings_name_the_environment_variables(monkeypatch):
    for var in ("BBRL_RWS_HOST", "BBRL_RWS_USER", "BBRL_RWS_PASSWORD"):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(RwsError, match="BBRL_RWS_HOST, BBRL_RWS_USER, BBRL_RWS_PASSWORD"):
        RwsDriver()


def test_live_driver_needs_a_calibrated_work_object(monkeypatch, fake_rws):
    _, conn = fake_rws
    monkeypatch.delenv("BBRL_WORK_OBJECT", raising=False)
    with pytest.raises(RwsError, match="work object"):
        RwsDriver(**conn, live=True)


def test_place_outside_the_reach_box_is_refused_before_any_motion(fake_rws):
    ctrl, conn = fake_rws
    d = _driver(conn, base_box_mm=[[-100, 100], [-100, 100], [0, 300]])
    d.pick("square", 0)
    n = len(ctrl.requests)
    with pytest.raises(SafetyError, match="base_box_mm"):
        d.place(Pose(4.0, 0.5, 0.0))  # x = 200 mm
    assert len(ctrl.requests) == n


def test_rapid_module_declares_every_symbol_and_code_the_client_uses():
    text = MODULE.read_text()
    declared = dict((name, typ) for typ, name in re.findall(r"^\s*PERS\s+(\w+)\s+(\w+)\s*:=", text, re.M))
    for name, typ in rws.SYMBOLS.items():
        assert declared.get(name) == typ, f"BBRL.mod must declare PERS {typ} {name}"
    consts = {n: int(v) for n, v in re.findall(r"CONST\s+num\s+(\w+)\s*:=\s*(-?\d+);", text)}
    for name in ("CMD_PICK", "CMD_PLACE", "CMD_RETREAT", "CMD_HOME", "STATUS_OK", "STATUS_PICK_FAILED", "STATUS_ERROR"):
        assert consts[name] == getattr(rws, name)
    assert consts["SHAPE_SQUARE"] == rws.SHAPE_CODES["square"]
    assert consts["SHAPE_TRAPEZOID"] == rws.SHAPE_CODES["trapezoid"]
    assert text.count("PROC ") == text.count("ENDPROC") and text.strip().endswith("ENDMODULE")
