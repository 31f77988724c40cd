"""The README's two commands, `.ci/run`, and the CLI's JSON summaries stay true."""

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]


def readme_commands() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)
    return [b.strip() for b in blocks[:2]]


def test_readme_opens_with_install_and_tour_then_install_and_test():
    tour, tests = readme_commands()
    assert "pip install" in tour and tour.endswith("steerlab tour")
    assert "pip install" in tests and '".[test]"' in tests and "pytest" in tests


def test_ci_runs_exactly_the_readme_test_command():
    ci_lines = [line.strip() for line in (ROOT / ".ci/run").read_text().splitlines()]
    assert readme_commands()[1] in ci_lines


def run_cli(*args, cwd):
    proc = subprocess.run(
        [sys.executable, "-m", "steerlab.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_collect_in_spawned_workers_prints_json_summary(tmp_path):
    summary = run_cli(
        "collect",
        "--episodes",
        "2",
        "--workers",
        "2",
        "--out",
        str(tmp_path / "d"),
        "--families",
        "reach",
        "--json",
        cwd=tmp_path,
    )
    assert summary["episodes"] == 2 and set(summary["success_rate"]) == {"reach"}
    assert len(list((tmp_path / "d").glob("episode_*.npz"))) == 2
    assert not list((tmp_path / "d").glob(".*tmp"))


def test_cli_errors_are_clear(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "steerlab.cli",
            "collect",
            "--episodes",
            "1",
            "--out",
            str(tmp_path),
            "--families",
            "juggle",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "juggle" in proc.stderr
