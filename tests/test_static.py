"""The package's types and lint: mypy (with the pydantic plugin) and ruff, as configured in pyproject.toml."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["agents", "world", "comms"]


# about 20 s of CPU for mypy without its cache (.mypy_cache, kept in the repository), well under 1 s after
# and for ruff; the bound leaves room for a machine shared with other work
@pytest.mark.timeout(600)
@pytest.mark.parametrize("command", [["mypy", *(a for p in PACKAGES for a in ("-p", p))],
                                     ["ruff", "check", *PACKAGES]], ids=["mypy", "ruff"])
def test_checker_passes(command: list[str]) -> None:
    done = subprocess.run([sys.executable, "-m", *command], cwd=ROOT, capture_output=True, text=True, timeout=540)
    assert done.returncode == 0, f"{' '.join(command)} failed:\n{done.stdout[-6000:]}{done.stderr[-2000:]}"
