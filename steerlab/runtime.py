"""Process-wide switches: the FAST test mode, headless rendering setup, and torch's CPU threads.

`FAST` is true when the environment variable ``STEERLAB_FAST`` is ``1`` (the test
suite sets it) or when running under CI; notebooks read it in their Configuration
cell to shrink their work.

`threads` is the one place that decides how many CPU threads torch uses in training and in
evaluation (the policy's inference in each evaluation process, `steerlab.control.run_jobs`):
the caller's count, else the user's ``OMP_NUM_THREADS``, else the CPUs this process may use
that other programs leave idle, shared among the processes working side by side. Two threads
on a machine with one core taken by another program run slower than one (each step waits for
the thread that shares its core), so a busy CPU is not counted. `use_threads` applies a count.
"""

import math
import os
import sys
import time
from contextlib import contextmanager

FAST: bool = os.environ.get("STEERLAB_FAST", "") == "1" or os.environ.get("CI", "") == "true"

# MuJoCo reads MUJOCO_GL when it is imported; default to EGL (headless, Mesa) unless
# the user chose otherwise. This module is imported before mujoco by steerlab/__init__.
os.environ.setdefault("MUJOCO_GL", "egl")

#: seconds over which `idle_cpus` watches the CPUs
IDLE_WINDOW_S = 0.25
#: the least idle share (0..1) over that window for a CPU to count as free
FREE_IDLE_SHARE = 0.75

_set_by_steerlab: int | None = None  # the count `use_threads` set last
_requested: int | None = None  # a command's --threads (`requested_threads`)


def max_threads() -> int:
    """The most threads a caller may ask for: this machine's CPUs (``os.cpu_count()``)."""
    return os.cpu_count() or 1


def check_threads(n: int) -> int:
    """``n`` if it is an int in 1..`max_threads`; else ValueError naming that range."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= max_threads():
        raise ValueError(f"threads must be in 1..{max_threads()} (this machine's CPUs), got {n!r}")
    return n


def allowed_cpus() -> set[int]:
    """The CPUs this process may run on (its affinity mask; all of them where there is none)."""
    if hasattr(os, "sched_getaffinity"):
        return set(os.sched_getaffinity(0))
    return set(range(max_threads()))


def _read(path: str) -> str:
    with open(path) as f:
        return f.read().strip()


def cpu_quota() -> float | None:
    """CPUs' worth of time a cgroup CPU quota grants (v2 ``cpu.max``, v1 ``cfs_quota_us``), or
    None where there is no quota."""
    for read in (
        lambda: _read("/sys/fs/cgroup/cpu.max").split(),
        lambda: [_read(f"/sys/fs/cgroup/cpu/cpu.cfs_{k}_us") for k in ("quota", "period")],
    ):
        try:
            quota, period = read()[:2]
            return None if quota in ("max", "-1") else int(quota) / int(period)
        except (OSError, ValueError, ZeroDivisionError):
            continue
    return None


def available_cpus() -> int:
    """How many CPUs this process may use: its affinity mask, under a cgroup CPU quota if any."""
    quota = cpu_quota()
    n = len(allowed_cpus())
    return n if quota is None else max(1, min(n, math.ceil(quota)))


def _cpu_times(cpus: set[int]) -> dict[int, tuple[int, int]]:
    """(idle, total) clock ticks since boot of each CPU in ``cpus``, from ``/proc/stat``."""
    times = {}
    with open("/proc/stat") as f:
        for line in f:
            name, *fields = line.split()
            if name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cpus:
                ticks = [int(v) for v in fields[:8]]  # user nice system idle iowait irq soft steal
                times[int(name[3:])] = (ticks[3] + ticks[4], sum(ticks))
    return times


def idle_cpus(window_s: float = IDLE_WINDOW_S) -> float:
    """CPUs' worth of idle time (0..`available_cpus`) among those this process may run on,
    watched over ``window_s`` seconds; `available_cpus` where ``/proc/stat`` cannot be read."""
    cpus = allowed_cpus()
    try:
        before = _cpu_times(cpus)
        time.sleep(window_s)
        after = _cpu_times(cpus)
    except (OSError, ValueError, IndexError):
        return float(available_cpus())
    idle = 0.0
    for cpu, (idle_end, total_end) in after.items():
        idle_start, total_start = before.get(cpu, (idle_end, total_end))
        total = total_end - total_start
        idle += (idle_end - idle_start) / total if total > 0 else 1.0
    return min(idle, float(available_cpus()))


def threads(requested: int | None = None, workers: int = 1) -> int:
    """torch CPU threads for each of ``workers`` processes that work side by side.

    requested: the caller's count (1..`max_threads`, else ValueError), used as given; None
    takes a command's ``--threads`` (`requested_threads`) if any. Otherwise the user's
    ``OMP_NUM_THREADS`` when set; otherwise the CPUs that are at least
    `FREE_IDLE_SHARE` idle (`idle_cpus`), shared among the workers, at least 1 each (so 1 when
    workers >= free CPUs) and never more than torch's current count unless `use_threads` set
    it: the user's ``torch.set_num_threads``, or torch's start-up count.
    """
    requested = _requested if requested is None else requested
    if requested is not None:
        return check_threads(requested)
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"threads: workers must be a positive int, got {workers!r}")
    given = os.environ.get("OMP_NUM_THREADS", "")
    if given.isdigit() and int(given) >= 1:
        return int(given)
    free = int(idle_cpus() + 1.0 - FREE_IDLE_SHARE)
    n = max(1, free // workers)
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != _set_by_steerlab:
        n = min(n, torch.get_num_threads())
    return n


def use_threads(n: int) -> int:
    """Set torch's CPU threads in this process to ``n`` (a positive int, as `threads` gives);
    returns ``n``. Also a spawned worker pool's ``initializer``."""
    global _set_by_steerlab
    import torch

    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"use_threads: want a positive int, got {n!r}")
    torch.set_num_threads(n)
    _set_by_steerlab = n
    return n


@contextmanager
def using_threads(n: int):
    """`use_threads` (``n``) inside the block; torch's count before it comes back after."""
    global _set_by_steerlab
    import torch

    before, marked = torch.get_num_threads(), _set_by_steerlab
    use_threads(n)
    try:
        yield n
    finally:
        torch.set_num_threads(before)
        _set_by_steerlab = marked


@contextmanager
def requested_threads(n: int | None):
    """Inside the block, `threads` gives ``n`` (1..`max_threads`: a command's ``--threads``)
    wherever its caller names no count; None leaves `threads` as it is."""
    global _requested
    before, _requested = _requested, None if n is None else check_threads(n)
    try:
        yield
    finally:
        _requested = before
