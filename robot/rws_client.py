"""A thin ABB Robot Web Services 2.0 client (OmniCore, RobotWare 7) on ``requests``.

One ``requests.Session`` (the controller's session cookies are reused), basic auth,
``Accept: application/hal+json;v=2.0`` on every request and
``Content-Type: application/x-www-form-urlencoded;v=2.0`` on every POST. RAPID symbols
are read with ``GET /rw/rapid/symbol/RAPID/<task>/<module>/<name>/data`` and written with
``POST …/data?mastership=implicit`` and the body ``value=<RAPID text>``; execution is
stopped with ``POST /rw/rapid/execution/stop``. The controller's certificate is
self-signed, so ``verify`` is off unless given a CA bundle path. Settings come from the
``BBRL_RWS_*`` environment variables (see :class:`RwsConfig`), never from committed files.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import requests

from robot.drivers import DriverError

log = logging.getLogger(__name__)

ACCEPT = "application/hal+json;v=2.0"
CONTENT_TYPE = "application/x-www-form-urlencoded;v=2.0"


class RwsError(DriverError):
    """A failed RWS request, a RAPID error status, or missing connection settings."""


class RwsTimeout(RwsError):
    """The controller did not finish a command in time; RAPID execution was stopped."""


@dataclass(frozen=True)
class RwsConfig:
    """Where and how to reach the controller. ``password`` is never shown in ``repr``."""

    host: str
    user: str
    password: str = field(repr=False)
    port: int = 443
    scheme: str = "https"
    verify: bool | str = False

    @property
    def base_url(self) -> str:
        return f"{self.scheme}://{self.host}:{self.port}"

    @staticmethod
    def resolve(
        host: str | None = None,
        port: int | None = None,
        user: str | None = None,
        password: str | None = None,
        scheme: str | None = None,
        verify: bool | str | None = None,
    ) -> RwsConfig:
        """Arguments first, then ``BBRL_RWS_*`` environment variables; :class:`RwsError` names what is missing."""
        env = os.environ
        host = host or env.get("BBRL_RWS_HOST")
        user = user or env.get("BBRL_RWS_USER")
        password = password or env.get("BBRL_RWS_PASSWORD")
        missing = [
            n for n, v in (("BBRL_RWS_HOST", host), ("BBRL_RWS_USER", user), ("BBRL_RWS_PASSWORD", password)) if not v
        ]
        if missing:
            raise RwsError(
                f"RWS connection settings missing: set the environment variable(s) {', '.join(missing)} "
                "(e.g. BBRL_RWS_HOST=192.168.125.1, BBRL_RWS_USER='Default User'); never commit them"
            )
        port_s = port if port is not None else env.get("BBRL_RWS_PORT", "443")
        try:
            port_i = int(port_s)
        except (TypeError, ValueError):
            raise RwsError(f"BBRL_RWS_PORT must be an integer, got {port_s!r}") from None
        scheme = scheme or env.get("BBRL_RWS_SCHEME", "https")
        if scheme not in ("http", "https"):
            raise RwsError(f"BBRL_RWS_SCHEME must be http or https, got {scheme!r}")
        if verify is None:
            raw = env.get("BBRL_RWS_VERIFY", "0")
            verify = {"0": False, "false": False, "1": True, "true": True}.get(raw.lower(), raw)
        return RwsConfig(str(host), str(user), str(password), port_i, scheme, verify)


def _num(v: float, digits: int) -> str:
    s = f"{v:.{digits}f}"
    return "0" if float(s) == 0 else s.rstrip("0").rstrip(".")


def format_pos(v: Sequence[float]) -> str:
    """A RAPID ``pos`` value ``[x,y,z]`` (mm)."""
    return "[" + ",".join(_num(float(c), 3) for c in v) + "]"


def format_robtarget(position_mm: Sequence[float], quaternion: Sequence[float], confdata: Sequence[int]) -> str:
    """A RAPID ``robtarget``: ``[[x,y,z],[q1,q2,q3,q4],[cf1,cf4,cf6,cfx],[9E9,…]]`` (mm, quaternion ``w`` first)."""
    q = np.asarray(quaternion, np.float64)
    q = q / np.linalg.norm(q)
    quat = "[" + ",".join(_num(float(c), 6) for c in q) + "]"
    conf = "[" + ",".join(str(int(c)) for c in confdata) + "]"
    return f"[{format_pos(position_mm)},{quat},{conf},[9E9,9E9,9E9,9E9,9E9,9E9]]"


def _parse_value(body: object, name: str) -> str:
    """The ``value`` of an RWS 2.0 symbol-data answer (``{"state": [{"_type": "rap-data", "value": …}]}``)."""
    if isinstance(body, dict):
        for key in ("state", "_embedded"):
            entries = body.get(key)
            if isinstance(entries, dict):
                entries = entries.get("resources")
            if isinstance(entries, list) and entries and isinstance(entries[0], dict) and "value" in entries[0]:
                return str(entries[0]["value"])
    raise RwsError(f"reading {name}: no value in the controller's answer {str(body)[:200]!r}")


class RwsClient:
    """A thin RWS 2.0 client for RAPID symbols and execution control (one session, basic auth)."""

    def __init__(self, config: RwsConfig, task: str = "T_ROB1", module: str = "BBRL", request_timeout_s: float = 5.0):
        self.config = config
        self.task, self.module = task, module
        self.request_timeout_s = float(request_timeout_s)
        self.session = requests.Session()
        self.session.auth = (config.user, config.password)
        self.session.verify = config.verify
        self.session.headers.update({"Accept": ACCEPT})
        if config.verify is False and config.scheme == "https":
            import urllib3

            urllib3.disable_warnings(urllib3.exceptions.InsecureRequestWarning)
            log.info("RWS: not verifying the controller's self-signed certificate (set BBRL_RWS_VERIFY to a CA file)")

    def symbol_path(self, name: str) -> str:
        return f"/rw/rapid/symbol/RAPID/{self.task}/{self.module}/{name}/data"

    def request(self, method: str, path: str, data: dict[str, str] | None = None, params: dict[str, str] | None = None):
        """One request; raises :class:`RwsError` with the controller's message on failure."""
        headers = {"Content-Type": CONTENT_TYPE} if method == "POST" else None
        url = self.config.base_url + path
        try:
            resp = self.session.request(
                method, url, data=data, params=params, headers=headers, timeout=self.request_timeout_s
            )
        except requests.RequestException as exc:
            raise RwsError(f"{method} {url}: {type(exc).__name__}: {exc}") from exc
        if resp.status_code >= 400:
            detail = resp.text[:300]
            try:
                detail = resp.json().get("status", {}).get("msg", detail)
            except ValueError:
                pass
            hint = " (check BBRL_RWS_USER/BBRL_RWS_PASSWORD)" if resp.status_code == 401 else ""
            raise RwsError(f"{method} {path}: HTTP {resp.status_code}{hint}: {detail}")
        return resp

    def read(self, name: str) -> str:
        """The current value of RAPID symbol ``name`` of the module, as RAPID text."""
        resp = self.request("GET", self.symbol_path(name))
        try:
            body = resp.json()
        except ValueError:
            raise RwsError(f"reading {name}: the controller's answer is not JSON: {resp.text[:200]!r}") from None
        return _parse_value(body, name)

    def write(self, name: str, value: str) -> None:
        """Set RAPID symbol ``name`` to ``value`` (RAPID text), taking mastership implicitly."""
        self.request("POST", self.symbol_path(name), data={"value": value}, params={"mastership": "implicit"})

    def execution_state(self) -> str | None:
        """``"running"`` or ``"stopped"`` (``None`` if the answer does not say)."""
        try:
            state = self.request("GET", "/rw/rapid/execution").json().get("state", [{}])
            return state[0].get("ctrlexecstate") if state else None
        except (ValueError, AttributeError, IndexError):
            return None

    def stop(self) -> None:
        """Stop RAPID execution."""
        self.request("POST", "/rw/rapid/execution/stop", data={"stopmode": "stop", "usetsp": "normal"})

    def close(self) -> None:
        try:
            self.request("GET", "/logout")
        except RwsError as exc:
            log.debug("RWS logout failed: %s", exc)
        self.session.close()
