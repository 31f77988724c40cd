"""torch's CPU threads (`steerlab.runtime.threads`): the caller's count, the user's, the idle
CPUs shared among workers; the --threads flags; evaluation workers' counts."""

import dataclasses
import os
import subprocess
import sys
import textwrap

import pytest
import torch

from steerlab import runtime
from steerlab.cli import build_parser
from steerlab.control.runner import controller_key, read_results, run_jobs

CPUS = os.cpu_count() or 1


@pytest.fixture
def machine(monkeypatch):
    """No OMP_NUM_THREADS, no --threads, and torch's count left as steerlab's own; returns a
    setter for how many CPUs' worth of idle time `idle_cpus` reports."""
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    before = torch.get_num_threads()
    runtime.use_threads(before)
    idle = {"cpus": float(CPUS)}
    monkeypatch.setattr(runtime, "idle_cpus", lambda window_s=None: idle["cpus"])
    yield lambda cpus: idle.update(cpus=float(cpus))
    torch.set_num_threads(before)


def test_a_requested_count_outside_the_machine_is_refused_naming_the_range():
    for bad in (0, -1, CPUS + 1, True, 1.5, "2"):
        with pytest.raises(ValueError, match=rf"1\.\.{CPUS}"):
            runtime.threads(bad)
    assert runtime.threads(1) == 1 and runtime.threads(CPUS) == CPUS
    with pytest.raises(ValueError, match="workers"):
        runtime.threads(workers=0)
    with pytest.raises(ValueError, match="positive"):
        runtime.use_threads(0)


def test_busy_cpus_are_not_counted_and_workers_share_the_free_ones(machine):
    machine(8.0)
    runtime.use_threads(8)  # steerlab's own count: no cap
    assert runtime.threads() == 8
    assert runtime.threads(workers=2) == 4
    assert runtime.threads(workers=3) == 2
    assert runtime.threads(workers=8) == runtime.threads(workers=16) == 1
    machine(1.0)  # one of two cores taken by another program
    assert runtime.threads() == 1
    machine(1.7)  # the second CPU is 70 % idle: not free (FREE_IDLE_SHARE 0.75)
    assert runtime.threads() == 1
    machine(1.8)
    assert runtime.threads() == 2
    machine(0.0)  # everything busy: still one thread
    assert runtime.threads() == 1


def test_the_users_counts_are_respected(machine, monkeypatch):
    machine(8.0)
    runtime.use_threads(2)  # whatever earlier tests left, steerlab's own count is now 2 ...
    torch.set_num_threads(1)  # ... and the user's torch.set_num_threads caps the pick
    assert runtime.threads() == 1
    runtime.use_threads(3)  # a count steerlab set itself does not
    assert runtime.threads() == 8
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the user's variable is used as given
    assert runtime.threads() == runtime.threads(workers=2) == 3
    assert runtime.threads(1) == 1  # the caller's count comes first
    with runtime.requested_threads(1):  # a command's --threads, where the caller names none
        assert runtime.threads() == runtime.threads(workers=2) == 1
    assert runtime.threads() == 3
    with pytest.raises(ValueError, match=rf"1\.\.{CPUS}"):
        with runtime.requested_threads(0):
            pass


def test_using_threads_gives_the_count_back():
    before = torch.get_num_threads()
    with runtime.using_threads(1) as n:
        assert n == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def test_a_cpu_held_by_a_busy_loop_is_seen_busy():
    """A process whose only CPU runs a busy loop finds no idle time there, and picks 1 thread."""
    cpu = min(runtime.allowed_cpus())
    child = textwrap.dedent(f"""
        import os, subprocess, sys, time
        os.sched_setaffinity(0, {{{cpu}}})
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        time.sleep(0.5)
        from steerlab import runtime
        print(runtime.idle_cpus(0.5), runtime.threads(), runtime.available_cpus())
        busy.kill()
    """)
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    out = subprocess.run(
        [sys.executable, "-c", child], capture_output=True, text=True, env=env, timeout=60
    )
    assert out.returncode == 0, out.stderr
    idle, threads, cpus = out.stdout.split()
    assert float(idle) < 0.25 and int(threads) == 1 and int(cpus) == 1


@pytest.mark.parametrize("command", ["train", "train-reasoner", "eval", "eval-policy"])
def test_threads_flags_refuse_counts_outside_the_machine(command, capsys):
    required = {
        "train": ["--data", "d", "--out", "o.pt"],
        "train-reasoner": ["--data", "d", "--out", "o.pt"],
        "eval": ["--suite", "oracle"],
        "eval-policy": ["--policy", "p.pt"],
    }[command]
    parser = build_parser()
    for bad in ("0", str(CPUS + 1)):
        with pytest.raises(SystemExit) as exit_:
            parser.parse_args([command, *required, "--threads", bad])
        assert exit_.value.code == 2
        assert f"--threads: threads must be in 1..{CPUS}" in capsys.readouterr().err
    args = parser.parse_args([command, *required, "--threads", "1"])
    assert (args.num_threads if command.startswith("train") else args.threads) == 1


@dataclasses.dataclass(frozen=True)
class ThreadSpec:
    """An episode that only reports its process's torch threads."""

    seed: int


def report_threads(spec, controller):
    """An episode function (top level: spawned workers import it by name)."""
    return {
        **dataclasses.asdict(spec),
        "controller": controller_key(controller),
        "threads": torch.get_num_threads(),
        "pid": os.getpid(),
    }


def test_evaluation_workers_take_the_requested_count(tmp_path):
    jobs = [(ThreadSpec(seed), {"policy": "none"}) for seed in range(3)]
    with runtime.requested_threads(1):  # `steerlab eval --threads 1`
        run_jobs(
            jobs, tmp_path / "pool.jsonl", workers=2, progress=False, episode_fn=report_threads
        )
    rows = read_results(tmp_path / "pool.jsonl")
    assert len(rows) == 3 and {r["threads"] for r in rows} == {1}
    assert os.getpid() not in {r["pid"] for r in rows}
    before = torch.get_num_threads()
    with runtime.requested_threads(CPUS):
        run_jobs(
            jobs, tmp_path / "here.jsonl", workers=1, progress=False, episode_fn=report_threads
        )
    rows = read_results(tmp_path / "here.jsonl")
    assert {r["threads"] for r in rows} == {CPUS} and {r["pid"] for r in rows} == {os.getpid()}
    assert torch.get_num_threads() == before  # this process's count came back
