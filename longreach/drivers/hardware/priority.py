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

* every Python thread of the process gets the same priority, not only the driver's own.
  They share the GIL: a real-time loop waiting for the GIL held by a normal thread that a
  busy process has pre-empted waits on that process (priority inversion). Measured beside
  two busy loops: `run-grid`'s writer thread (normal priority, writing the last trial's
  parquet while the next one runs) stalled the loop for ticks of 70–210 ms, a tip 16 mm
  behind the square. So each tick ``adopt()`` puts every Python thread started by anyone
  (a writer pool, a progress listener, a timer) at the loop's policy, and ``release`` gives
  the adopted ones still alive their own back. Threads a library starts outside Python
  (BLAS, OpenMP, Arrow, OpenCV pools) never hold the GIL and stay as they are;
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
#: Python threads adopt() moved: native id → (thread, its (policy, priority, nice) before, or None
#: when it was at the policy already: a device thread that joined, nothing to give back)
_adopted: dict[int, tuple] = {}
_lock = threading.Lock()
_warned = False


def check_policy(policy) -> str:
    p = str(policy).strip().lower()
    if p not in POLICIES:
        raise ConfigError(f"hardware backend: option priority must be one of {', '.join(POLICIES)}, not {policy!r}")
    return p


def _snapshot(tid: int | None = None):
    tid = threading.get_native_id() if tid is None else tid
    try:
        return (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority,
                os.getpriority(os.PRIO_PROCESS, tid))
    except (AttributeError, OSError):  # not Linux
        return None


def _apply(policy: str, tid: int | None = None) -> bool:
    """Put thread ``tid`` (default: the calling one) at ``policy``; False (logged once) when not permitted."""
    global _warned
    tid = threading.get_native_id() if tid is None else tid
    try:
        if policy == "rr":
            os.sched_setscheduler(tid, os.SCHED_RR | os.SCHED_RESET_ON_FORK, os.sched_param(RT_PRIORITY))
        elif policy == "nice":
            if os.getpriority(os.PRIO_PROCESS, tid) > NICE:
                os.setpriority(os.PRIO_PROCESS, tid, NICE)
        return True
    except ProcessLookupError:  # another thread that has just ended
        return False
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


def _at(policy: str, before) -> bool:
    sched, _prio, nice = before
    return sched & ~os.SCHED_RESET_ON_FORK == os.SCHED_RR if policy == "rr" else nice <= NICE


def adopt() -> None:
    """From the loop, each tick: every Python thread not yet at the enabled driver's policy is
    put at it (see the module: a normal thread holding the GIL stalls the loop). Cheap when
    nothing new started: one ``threading.enumerate()`` and a dict look-up per thread."""
    if not _wanted or _warned or not hasattr(os, "sched_setscheduler"):  # none enabled, not permitted, not Linux
        return
    with _lock:
        policy = _wanted[-1] if _wanted else "normal"
        if policy == "normal":
            return
        threads = threading.enumerate()
        for t in threads:
            tid = t.native_id
            known = _adopted.get(tid)
            if tid is None or (known is not None and known[0] is t):
                continue
            before = _snapshot(tid)
            if before is None:
                continue  # it has just ended
            if _at(policy, before):
                _adopted[tid] = (t, None)
            elif _apply(policy, tid):
                _adopted[tid] = (t, before)
            elif _warned:
                return  # not permitted (logged once)
        if len(_adopted) > 2 * len(threads) + 16:  # timers come and go: forget the ended ones
            for tid in [k for k, (t, _) in _adopted.items() if not t.is_alive()]:
                del _adopted[tid]


def _give_back_adopted() -> None:
    """The adopted threads still alive get their own policy back (called with ``_lock`` held)."""
    for tid, (t, before) in _adopted.items():
        if before is None or not t.is_alive() or t.native_id != tid:
            continue
        try:
            os.sched_setscheduler(tid, before[0], os.sched_param(before[1]))
            os.setpriority(os.PRIO_PROCESS, tid, before[2])
        except OSError as exc:
            log.debug("hardware: could not restore thread %s's priority: %s", t.name, exc)
    _adopted.clear()


def release(token) -> None:
    """From the thread that enabled the driver, at shutdown: its old policy back."""
    if token is None:
        return
    tid, before, policy = token
    with _lock:
        if policy in _wanted:
            _wanted.remove(policy)
        if not _wanted:
            _give_back_adopted()
    if tid is None or tid != threading.get_native_id() or before is None:
        return
    sched, prio, nice = before
    try:
        os.sched_setscheduler(tid, sched, os.sched_param(prio))
        os.setpriority(os.PRIO_PROCESS, tid, nice)
    except OSError as exc:
        log.debug("hardware: could not restore the thread's priority: %s", exc)
