"""A wheel install (not ``-e``) finds the shipped checkpoints and results."""

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_a_wheel_install_finds_data_samples(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
        ],
        check=True,
    )
    env = tmp_path / "env"
    venv.create(env, with_pip=False)
    (wheel,) = wheels.glob("steerlab-*.whl")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--ignore-installed",
            "-q",
            "--prefix",
            str(env),
            str(wheel),
        ],
        check=True,
    )
    # steerlab.io needs nothing beyond the standard library, so the bare environment can run it
    out = subprocess.run(
        [
            str(env / "bin" / "python"),
            "-c",
            "from steerlab.io import data_samples; print(data_samples())",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
        env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},  # the installed copy only
    ).stdout.strip()
    shipped = Path(out)
    assert shipped.is_relative_to(env) and shipped != ROOT / "data_samples"
    for name in ("steerable.pt", "baseline.pt", "reasoner.pt", "reasoner_noreason.pt"):
        assert (shipped / "checkpoints" / name).stat().st_size == (
            ROOT / "data_samples" / "checkpoints" / name
        ).stat().st_size
    assert sorted(p.name for p in (shipped / "results").glob("*.json")) == sorted(
        p.name for p in (ROOT / "data_samples" / "results").glob("*.json")
    )
