"""Side-by-side benchmarks: this checkout against another commit, in one run.

``worktree(rev)`` checks ``rev`` out into a temporary git worktree (removed afterwards);
``run_json(root, module, args)`` runs ``python -m <module> <args>`` with that tree's code (the
working directory and the front of ``PYTHONPATH`` are the tree, so its packages are imported,
not this checkout's) and returns the JSON object it printed. The benchmarks alternate the two
trees round by round, so a shared machine's load falls on both alike, and report medians.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def worktree(rev: str) -> Iterator[Path]:
    """A detached git worktree of ``rev`` (a commit, branch or tag of this repository)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench-against-"))
    root = tmp / "tree"
    subprocess.run(
        ["git", "-C", str(HERE), "worktree", "add", "--detach", "--quiet", str(root), rev],
        check=True,
    )
    try:
        yield root
    finally:
        subprocess.run(
            ["git", "-C", str(HERE), "worktree", "remove", "--force", str(root)], check=False
        )
        shutil.rmtree(tmp, ignore_errors=True)


def tree_env(root: Path) -> dict:
    """The environment that makes ``python -m ...`` import ``root``'s packages, with bytecode
    cached as an installed package has it (PYTHONDONTWRITEBYTECODE, if set in the calling
    shell, would make every start compile all our modules from source again)."""
    env = {**os.environ, "MAVLINK20": "1", "OMP_NUM_THREADS": "1"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def revision(root: Path) -> str:
    out = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    return out.stdout.strip() or "unknown"


def run_json(root: Path, module: str, args: list[str], timeout: float = 1800) -> dict:
    """``python -m module args`` in ``root``; the last line of its output that is JSON."""
    out = subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=root,
        env=tree_env(root),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        raise RuntimeError(f"{module} in {root} failed ({out.returncode}): {out.stderr[-1500:]}")
    return json.loads(lines[-1])


def median_of(runs: list[dict], key: str):
    vals = [r[key] for r in runs if isinstance(r.get(key), int | float)]
    return round(statistics.median(vals), 4) if vals else None
