"""Scheduling priority of the control loop and the device threads.

A real robot's control process runs above everything else on its computer: ros2_control
puts its loop in ``SCHED_FIFO``. Here the loop is one Python thread, and the device I/O
(and, emulated, the devices themselves, which stand in for motors and servos with CPUs
of their own) more threads of the same process. Measured on the shared 2-core test box
beside two busy loops, a thread sleeping 10 ms wakes up to 10–17 ms late at normal
priority *or* at nice −10 (the fair scheduler lets a running busy loop finish its slice),
and 0.24 ms late at most in ``SCHED_RR``. The loop makes ~10 thread hand-offs a tick
(each CAN and Dynamixel request waits for a device thread): at normal priority their
tails add up to ticks 80–130 ms late, a tip 10 mm behind its reference.

``priority = "rr"`` (default) puts the thread that enables the driver and every device
thread in ``SCHED_RR`` at ``RT_PRIORITY`` (10: modest, below the kernel's interrupt
threads at 50); ``"nice"`` gives them nice −10 instead; ``"normal"`` leaves them alone.
Rules that keep real-time priority safe here:

* every thread of the process that takes part gets the same priority. They share the
  GIL: a real-time loop waiting for the GIL held by a normal thread that a busy process
  has pre-empted would wait on that process (priority inversion);
* none of them spins: the loop sleeps to its next tick, the device threads block on
  their sockets, queues and ptys; round-robin (not FIFO) shares a core among them
  should one compute for long (``emulate_camera = "render"``, ~70 ms a frame), and the
  kernel's real-time throttling (``sched_rt_runtime_us``, 95 %) bounds them anyway;
* ``SCHED_RESET_ON_FORK``: a process or thread started from one of them starts at
  normal priority (a worker pool forked meanwhile must not inherit it). Each device
  thread therefore asks for itself as it starts (``join()``).

Real-time priority needs ``CAP_SYS_NICE`` (root, or ``ulimit -r``); without it the driver
logs once and runs at normal priority. The enabling thread's old policy comes back at
shutdown.
"""

from __future__ import annotations

import logging
import os
import threading

from ...errors import ConfigError

log = logging.getLogger(__name__)

POLICIES = ("rr", "nice", "normal")
RT_PRIORITY = 10
NICE = -10

_wanted: list[str] = []  # the policies asked for by the enabled drivers (the last one holds)
_lock = threading.Lock()
_warned = False


def check_policy(policy) -> str:
    p = str(policy).strip().lower()
    if p not in POLICIES:
        raise ConfigError(f"hardware backend: option priority must be one of {', '.join(POLICIES)}, not {policy!r}")
    return p


def _snapshot():
    tid = threading.get_native_id()
    try:
        return (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority,
                os.getpriority(os.PRIO_PROCESS, tid))
    except (AttributeError, OSError):  # not Linux
        return None


def _apply(policy: str) -> bool:
    """Put the calling thread at ``policy``; False (logged once) when not permitted."""
    global _warned
    tid = threading.get_native_id()
    try:
        if policy == "rr":
            os.sched_setscheduler(tid, os.SCHED_RR | os.SCHED_RESET_ON_FORK, os.sched_param(RT_PRIORITY))
        elif policy == "nice":
            if os.getpriority(os.PRIO_PROCESS, tid) > NICE:
                os.setpriority(os.PRIO_PROCESS, tid, NICE)
        return True
    except (AttributeError, OSError) as exc:
        if not _warned:
            _warned = True
            log.warning("hardware: cannot raise the control threads' priority (%s, %s): they run at normal "
                        "priority, and a busy machine can make the control loop late (needs CAP_SYS_NICE)",
                        policy, exc)
        return False


def request(policy: str):
    """From the thread that enables a driver: raise it to ``policy`` and let device threads
    started from now on ``join()`` it. Returns a token for ``release``."""
    policy = check_policy(policy)
    before = _snapshot()
    with _lock:
        _wanted.append(policy)
    if policy != "normal" and before is not None and _apply(policy):
        log.debug("hardware: control loop and device threads at priority %s", policy)
        return threading.get_native_id(), before, policy
    return None, None, policy


def join() -> None:
    """At the start of a device thread: the priority of the enabled driver's loop, if any."""
    with _lock:
        policy = _wanted[-1] if _wanted else "normal"
    if policy != "normal":
        _apply(policy)


def release(token) -> None:
    """From the thread that enabled the driver, at shutdown: its old policy back."""
    if token is None:
        return
    tid, before, policy = token
    with _lock:
        if policy in _wanted:
            _wanted.remove(policy)
    if tid is None or tid != threading.get_native_id() or before is None:
        return
    sched, prio, nice = before
    try:
        os.sched_setscheduler(tid, sched, os.sched_param(prio))
        os.setpriority(os.PRIO_PROCESS, tid, nice)
    except OSError as exc:
        log.debug("hardware: could not restore the thread's priority: %s", exc)
