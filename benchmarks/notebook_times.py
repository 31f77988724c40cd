"""Benchmark: every notebook run headless at its default configuration, claimed vs measured time.

Each notebook runs top to bottom in a fresh kernel (nbclient), one at a time, with
``STEERLAB_FAST`` unset (and ``CI`` cleared, which would switch FAST on too), in a scratch copy
of the course folder: a fresh ``runs/`` each time, so no experiment resumes from an earlier
run's files, and nothing is written into the checkout. The table gives the time the title cell
claims ("**Time:** about 6 minutes", or a range "4–6 minutes") beside the time it took, the
machine's load average before and after, and the slowest cells. A claim holds when the measured
time is within ±25 % of it (of the range's ends for a range). The course aims: each notebook
at most 15 minutes, all of them at most 60.

    python benchmarks/notebook_times.py                  # every notebook (about half an hour)
    python benchmarks/notebook_times.py 03 05            # by number
    python benchmarks/notebook_times.py --fast           # the test mode (STEERLAB_FAST=1)

Measure on a quiet machine: with another program on a core, a notebook that trains takes
two to three times as long. The JSON (``--out``) records the load beside every figure, and the
CPU minutes the kernel and its worker processes used, which load changes far less: on two quiet
cores a notebook's wall time lies between half its CPU time (both cores busy throughout) and
all of it (one busy).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
TOLERANCE = 0.25
EACH_MAX, COURSE_MAX = 15.0, 60.0  # minutes

#: "**Time:** about 6 minutes", "**Time:** 4–6 minutes" or "**Time:** under 1 minute": the
#: first figure after "Time:"
CLAIM = re.compile(
    r"\*\*Time:\*\*[^0-9]*?(under\s+)?(\d+(?:\.\d+)?)(?:\s*[–-]\s*(\d+(?:\.\d+)?))?\s*min"
)


def claimed_minutes(path: Path) -> tuple[float, float] | None:
    """The (low, high) minutes a notebook's title cell claims at its defaults ("under N": 0 to
    N); None if it claims none."""
    nb = json.loads(path.read_text())
    match = CLAIM.search("".join(nb["cells"][0]["source"]))
    if not match:
        return None
    under, low, high = match.groups()
    if under:
        return 0.0, float(low)
    return float(low), float(high or low)


def holds(claim: tuple[float, float] | None, minutes: float) -> bool | None:
    """Whether ``minutes`` is within ±25 % of the claim (None: nothing claimed)."""
    if claim is None:
        return None
    return claim[0] * (1 - TOLERANCE) <= minutes <= claim[1] * (1 + TOLERANCE)


def scratch_course() -> Path:
    """A temporary folder laid out like the checkout for a notebook: ``notebooks/`` (empty,
    the kernel's working folder) beside a link to ``data_samples/``."""
    folder = Path(tempfile.mkdtemp(prefix="steerlab_nbtimes_"))
    (folder / "notebooks").mkdir()
    (folder / "data_samples").symlink_to(ROOT / "data_samples")
    return folder


def kernel_env(fast: bool) -> dict:
    """This process's environment for the kernel: FAST as asked, steerlab importable, Agg plots."""
    env = dict(os.environ)
    env.pop("CI", None)
    env["STEERLAB_FAST"] = "1" if fast else "0"
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    return env


def cell_seconds(cell) -> float | None:
    """A cell's run time from the timestamps nbclient records in its metadata."""
    from datetime import datetime

    stamps = cell.get("metadata", {}).get("execution", {})
    start, end = stamps.get("iopub.execute_input"), stamps.get("shell.execute_reply")
    if not (start and end):
        return None
    parse = lambda s: datetime.fromisoformat(s.replace("Z", "+00:00"))  # noqa: E731
    return (parse(end) - parse(start)).total_seconds()


def run_notebook(path: Path, fast: bool, timeout: int, keep: Path | None) -> dict:
    """Run one notebook in a scratch course folder; its minutes, load and slowest cells."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError

    nb = nbformat.read(path, as_version=4)
    folder = scratch_course()
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(kernel_env(fast))  # the kernel inherits this process's environment
    load_before = os.getloadavg()
    error = None
    cpu0 = os.times()
    t0 = time.perf_counter()
    try:
        client = NotebookClient(
            nb,
            timeout=timeout,
            kernel_name="python3",
            resources={"metadata": {"path": str(folder / "notebooks")}},
        )
        client.execute()
    except (CellExecutionError, CellTimeoutError) as err:
        error = str(err).strip().splitlines()[-1][:300]
    finally:
        seconds = time.perf_counter() - t0
        os.environ.clear()
        os.environ.update(saved)
    load_after = os.getloadavg()
    cpu1 = os.times()  # the kernel and its workers, once they have exited and been waited for
    cpu = sum(getattr(cpu1, k) - getattr(cpu0, k) for k in ("children_user", "children_system"))
    cells = [
        (cell_seconds(c), i, "".join(c["source"]).splitlines()[0][:60])
        for i, c in enumerate(nb.cells)
        if c["cell_type"] == "code" and c["source"].strip()
    ]
    slowest = sorted((c for c in cells if c[0] is not None), reverse=True)[:3]
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, keep / path.name)
    shutil.rmtree(folder, ignore_errors=True)
    return {
        "notebook": path.stem,
        "claimed_minutes": None if fast else claimed_minutes(path),
        "minutes": round(seconds / 60, 2),
        "cpu_minutes": round(cpu / 60, 2),
        "nice": os.nice(0),  # this process's and the kernel's priority (0 unless run under nice)
        "load_before": [round(x, 2) for x in load_before],
        "load_after": [round(x, 2) for x in load_after],
        "slowest_cells": [
            {"cell": i, "seconds": round(s, 1), "first_line": t} for s, i, t in slowest
        ],
        "error": error,
    }


def merged(out: Path, rows: list[dict], fast: bool, cpus: int) -> dict:
    """The results file with ``rows`` in place of its rows for the same notebooks (a run of a
    few notebooks keeps the others' last figures, each with its own date and load)."""
    now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    old = json.loads(out.read_text()) if out.is_file() else {}
    kept = {r["notebook"]: r for r in old.get("notebooks", []) if old.get("fast") == fast}
    kept.update({r["notebook"]: {**r, "created": now, "cpus": cpus} for r in rows})
    notebooks = [kept[k] for k in sorted(kept)]
    return {
        "command": "python benchmarks/notebook_times.py" + (" --fast" if fast else ""),
        "fast": fast,
        "tolerance": TOLERANCE,
        "notebooks": notebooks,
        "total_minutes": round(sum(r["minutes"] for r in notebooks), 2),
    }


def claim_text(claim) -> str:
    if claim is None:
        return "-"
    low, high = claim
    return f"{low:g}" if low == high else f"{low:g}–{high:g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("which", nargs="*", help="notebook numbers or names (default: all)")
    parser.add_argument("--fast", action="store_true", help="run under STEERLAB_FAST=1 instead")
    parser.add_argument("--timeout", type=int, default=1800, help="seconds per cell (default 1800)")
    parser.add_argument(
        "--out",
        default=None,
        help="JSON file to write (default benchmarks/results/notebook_times[_fast].json)",
    )
    parser.add_argument("--keep", default=None, help="folder to keep the executed notebooks in")
    args = parser.parse_args(argv)
    paths = sorted(NOTEBOOKS.glob("*.ipynb"))
    if args.which:
        paths = [p for p in paths if any(p.stem.startswith(w) for w in args.which)]
        if not paths:
            parser.error(f"no notebook matches {args.which}")
    out = Path(
        args.out or ROOT / "benchmarks" / "results" / f"notebook_times{'_fast' * args.fast}.json"
    )
    cpus = len(os.sched_getaffinity(0))
    print(f"{len(paths)} notebooks, {'FAST' if args.fast else 'defaults'}, {cpus} CPUs", flush=True)
    print(
        f"{'notebook':<36} {'claimed':>8} {'measured':>9} {'holds':>6} {'CPU min':>8}"
        "  load (1-min) before/after"
    )
    rows = []
    for path in paths:
        row = run_notebook(path, args.fast, args.timeout, Path(args.keep) if args.keep else None)
        row["holds"] = holds(row["claimed_minutes"], row["minutes"])
        rows.append(row)
        ok = {True: "yes", False: "NO", None: "-"}[row["holds"]]
        print(
            f"{row['notebook']:<36} {claim_text(row['claimed_minutes']):>8} "
            f"{row['minutes']:>9.1f} {ok:>6} {row['cpu_minutes']:>8.1f}  "
            f"{row['load_before'][0]:.1f} / {row['load_after'][0]:.1f}"
            + (f"  ERROR: {row['error']}" if row["error"] else ""),
            flush=True,
        )
        for c in row["slowest_cells"]:
            print(f"    cell {c['cell']:>2}: {c['seconds']:6.1f} s  {c['first_line']}")
        out.parent.mkdir(parents=True, exist_ok=True)  # after each notebook: a stopped run keeps it
        out.write_text(json.dumps(merged(out, [row], args.fast, cpus), indent=1) + "\n")
    total = round(sum(r["minutes"] for r in rows), 2)
    over = [r["notebook"] for r in rows if r["minutes"] > EACH_MAX]
    print(f"{'total':<36} {'':>8} {total:>9.1f}")
    if not args.fast:
        print(
            f"each notebook <= {EACH_MAX:g} min: "
            f"{'yes' if not over else 'NO: ' + ', '.join(over)}; "
            f"the course <= {COURSE_MAX:g} min: {'yes' if total <= COURSE_MAX else 'NO'}"
            + ("" if len(rows) == len(list(NOTEBOOKS.glob("*.ipynb"))) else " (of those run)")
        )
    print("wrote", out)
    return 1 if any(r["error"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
