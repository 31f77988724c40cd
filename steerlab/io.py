"""Files that are never half-written, JSON with clear errors, and the names of code and checkpoints.

The base floor: every other module may import it; it imports nothing of steerlab's but the version.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

_UMASK = os.umask(0)  # read the process umask once ...
os.umask(_UMASK)  # ... and put it back


def atomic_write(path: Path, write) -> None:
    """Call ``write(fileobj)`` on a temp file beside ``path`` and rename it into place."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual mode
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically write ``obj`` as indented JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(json.dumps(obj, indent=2, sort_keys=True).encode()))
    return path


def read_json(
    path: str | os.PathLike, what: str, error: type[ValueError] = ValueError, hint: str = ""
) -> Any:
    """The parsed JSON at ``path``: FileNotFoundError if it is absent (``hint`` appended), ``error``
    if it is not valid JSON; both messages name ``what`` and the path."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist{hint}")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise error(f"{what} {str(path)!r} is not valid JSON: {exc}") from None


def code_version() -> str:
    """The git commit of the steerlab checkout (``+dirty`` with local edits), or the package
    version."""
    try:
        here = Path(__file__).parent
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
        if out.returncode == 0:
            dirty = subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=here,
                capture_output=True,
                text=True,
                timeout=5,
            ).stdout.strip()
            return out.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    from steerlab import __version__

    return __version__


def file_digest(path: str | os.PathLike) -> str:
    """First 12 hex digits of the SHA-256 of a file (names a checkpoint in results)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:12]


def data_samples() -> Path:
    """The shipped ``data_samples/`` folder (checkpoints, reference results): the checkout's own
    beside the package, else the copy a wheel installs under ``<prefix>/share/steerlab/``."""
    checkout = Path(__file__).resolve().parents[1] / "data_samples"
    if checkout.is_dir():
        return checkout
    installed = Path(sys.prefix) / "share" / "steerlab" / "data_samples"
    if installed.is_dir():
        return installed
    raise FileNotFoundError(
        f"steerlab's data_samples/ is neither at {checkout} nor at {installed}; "
        "reinstall steerlab (pip install steerlab) or pass the checkpoint paths explicitly"
    )
