"""One robot interface, many backends (the python-can ``BusABC`` pattern).

``RobotDriver``'s public methods do the shared work — joint/velocity limit checks
before every command, the safe stop, idempotent shutdown, the context manager —
and each backend fills a few private hooks (``_enable``, ``_read_state``,
``_read_sensors``, ``_send_velocity``, ``_wait_tick``, ``_stop``, ``_shutdown``).
The trial loop only ever talks to ``RobotDriver``; it never asks which backend it
drives. What a backend can do beyond that is declared here with its default
(``supports_batch``, ``supports_design``, ``supports_payload``, ``file_options``,
``option_names``, ``design_model``, ``set_payload``): the runner asks these, never a
backend's name. Backends are registered by name in ``registry`` (and by other packages
through the ``longreach.backends`` entry-point group) and imported lazily, so a missing
vendor SDK never breaks the rest.
"""

from __future__ import annotations

import abc
import inspect
import logging
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, HardwareError
from ..robot import Robot

log = logging.getLogger(__name__)

@dataclass
class JointState:
    """Joint positions (user-facing, SI) and velocities at controller time t_s."""

    t_s: float
    q: np.ndarray
    qd: np.ndarray


@dataclass
class Sensors:
    """Everything but the joints, each with its own timestamp (None = no reading this tick).

    ``boom_wheel_m``/``boom_wheel_m_s``: boom position/velocity from the encoder wheel
    against the boom (what the PI loop closes on). ``tag_poses``: {tag_id: 4x4 pose of
    the end-effector in the task frame estimated from that tag} at ``tag_t_s``.
    ``mocap_m``: ground-truth tip position in the task frame at ``mocap_t_s``; a backend
    may return every sample since the last read, ``mocap_m`` (k, 3) at ``mocap_t_s`` (k,).
    A backend stepping B robots in lockstep gives each array a leading axis B (tag
    poses NaN where that robot's camera did not see the tag). A driver does not fuse
    or filter the tags: the trial loop does (``control.pose``), the same for every backend.
    """

    t_s: float
    boom_wheel_m: float | None = None
    boom_wheel_m_s: float | None = None
    tag_poses: dict[int, np.ndarray] = field(default_factory=dict)
    tag_t_s: float | None = None
    mocap_m: np.ndarray | None = None
    mocap_t_s: float | None = None


class RobotDriver(abc.ABC):
    """The robot as the controller sees it, whatever drives it."""

    backend: str = "?"
    #: what a trial records as ground truth: "mocap" (``Sensors.mocap_m``, a motion-capture
    #: stream, real or simulated) or "camera" (a robot without one: its fused camera pose)
    ground_truth: str = "mocap"

    # ---- capabilities (what the runner and the experiments ask; a backend overrides) -----------
    #: ``batch=B`` in the constructor steps B robots in lockstep (every array gains an axis B)
    supports_batch: bool = False
    #: ``design={"g_m_s2": …, "end_mass_kg": …, "EI_scale": …}`` in the constructor changes the
    #: robot itself (and ``design_model`` says how the controller's model changes with it)
    supports_design: bool = False
    #: ``set_payload(load_n)`` hangs a static tip load (else a person does, by hand)
    supports_payload: bool = False
    #: options whose value is a file the run depends on (recorded with its sha256 in run.toml)
    file_options: tuple[str, ...] = ()

    @classmethod
    def option_names(cls) -> frozenset | None:
        """The options the constructor takes (None: any keyword). ``run-grid --option`` routes
        only these here. Default: the constructor's keyword arguments."""
        params = inspect.signature(cls.__init__).parameters
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
            return None
        return frozenset(params) - {"self", "robot"}

    @classmethod
    def design_model(cls, model, design: dict):
        """The controller's model of a robot of ``design`` (a backend with ``supports_design``)."""
        if not design:
            return model
        raise ConfigError(f"backend '{cls.backend}' cannot change the robot's design ({', '.join(design)})")

    @classmethod
    def backend_for(cls, options: dict) -> str | None:
        """Another registered backend that should run with these ``options`` (None: this one)."""
        return None

    def set_payload(self, load_n: float) -> None:
        """Hang ``load_n`` (N) at the tip (a backend with ``supports_payload``)."""
        raise ConfigError(f"{self.backend}: cannot hang a payload (a person hangs it on the robot)")

    def __init__(self, robot: Robot, period_s: float = 0.01):
        self.robot = robot
        self.period_s = float(period_s)
        self._enabled = False
        self._closed = False
        self.fault: str | None = None

    # ---- public API (shared work) -----------------------------------------------------
    def enable(self) -> None:
        """Power the devices and take commands; after a fault, starts afresh (``fault`` cleared)."""
        if self._closed:
            raise HardwareError(f"{self.backend}: driver already shut down")
        self.fault = None
        self._enable()
        self._enabled = True

    def disable(self) -> None:
        if self._enabled:
            self._disable()
            self._enabled = False

    def read_state(self) -> JointState:
        return self._read_state()

    def read_sensors(self) -> Sensors:
        return self._read_sensors()

    def command_velocity(self, qd) -> np.ndarray:
        """Send joint velocities, clamped to the velocity limits and stopped at joint limits.

        Returns the velocities actually sent.
        """
        if not self._enabled:
            raise HardwareError(f"{self.backend}: command_velocity before enable()")
        qd = np.asarray(qd, dtype=float)
        q = self._read_state().q
        # (n,) for one robot; (B, n) for a backend that steps B robots in lockstep
        if qd.shape != np.shape(q) or qd.shape[-1:] != (self.robot.n_joints,) or not np.isfinite(qd).all():
            raise HardwareError(f"{self.backend}: bad joint velocity command {qd!r}")
        vel = self.robot.velocity
        v = np.minimum(np.maximum(qd, -vel), vel)  # np.clip's numbers (finite), fewer calls: once a tick
        # never drive further past a limit: allow only motion back inside
        nxt = q + v * self.period_s
        past = ((nxt > self.robot.upper) & (v > 0)) | ((nxt < self.robot.lower) & (v < 0))
        if past.any():
            v = np.where(past, 0.0, v)
        self._send_velocity(v)
        return v

    def prepare_trial(self, **setup) -> None:
        """Before a trial: tell the backend what the trial expects (``q_start`` (…, n), the
        task frame ``task_frame`` (…, 4, 4) in the base frame, ``seed``). A simulator
        resets its plant there; a real robot ignores it (the trial loop drives to
        ``q_start`` itself). Never required for correctness of the trial loop."""
        self._prepare_trial(**setup)

    def need_camera(self, needed: bool) -> None:
        """The trial loop servoes on the camera from now on (``True``: the hold and the lap) or
        no longer does (``False``: the approach, between trials). A backend that faults on lost
        tags checks only while it is needed (the tags are not in view during the approach)."""
        self._need_camera(bool(needed))

    def wait_tick(self) -> float:
        """Advance to the next control period; returns the new controller time (s)."""
        return self._wait_tick()

    def retire(self, ended) -> None:
        """The trial loop is done with the robots ``ended`` marks (a bool per robot of the batch)
        until the next ``prepare_trial``: their trials have ended, they get zero commands and
        their readings are no longer used. A lockstep simulator may stop stepping them (their
        readings then hold or read NaN); a real robot ignores it (the default)."""
        self._retire(ended)

    def safe_stop(self, reason: str = "") -> None:
        """Zero velocity and hold; safe to call at any time, any number of times."""
        if reason:
            log.warning("%s safe stop: %s", self.backend, reason)
            self.fault = self.fault or reason
        try:
            self._stop()
        except Exception as exc:  # a stop must not raise over the original fault
            log.error("%s: error during safe stop: %s", self.backend, exc)

    def shutdown(self) -> None:
        """Stop, disable and release the devices. Idempotent."""
        if self._closed:
            return
        try:
            self.safe_stop()
            self.disable()
        finally:
            self._closed = True
            self._shutdown()

    def __enter__(self) -> "RobotDriver":
        self.enable()
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    # ---- hooks for backends -------------------------------------------------------------
    @abc.abstractmethod
    def _enable(self) -> None: ...

    def _disable(self) -> None:
        pass

    @abc.abstractmethod
    def _read_state(self) -> JointState: ...

    @abc.abstractmethod
    def _read_sensors(self) -> Sensors: ...

    @abc.abstractmethod
    def _send_velocity(self, qd: np.ndarray) -> None: ...

    @abc.abstractmethod
    def _wait_tick(self) -> float: ...

    def _prepare_trial(self, **setup) -> None:
        pass

    def _need_camera(self, needed: bool) -> None:
        pass

    def _retire(self, ended) -> None:
        pass

    def _stop(self) -> None:
        self._send_velocity(np.zeros(self.robot.n_joints))

    def _shutdown(self) -> None:
        pass


def open_robot(backend: str, robot: Robot, **options) -> RobotDriver:
    """Make the driver registered as ``backend`` (not yet enabled: use ``with``); see ``registry``."""
    from .registry import open_robot as _open

    return _open(backend, robot, **options)
