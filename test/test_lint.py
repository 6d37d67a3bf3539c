"""Lint: ruff (flake8's E, F, W and pydocstyle's D rules; config in ruff.toml) finds nothing."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
TARGETS = ["cone_manipulator", "test", "bench", "setup.py"]


def _ruff() -> str:
    beside_python = Path(sys.executable).with_name("ruff")
    if beside_python.exists():
        return str(beside_python)
    found = shutil.which("ruff")
    if found is None:
        pytest.fail("ruff is not installed (tools/setup.sh installs it into .venv)")
    return found


@pytest.mark.timeout(120)
def test_ruff_finds_nothing():
    """ruff check passes on the package, the tests and the benchmarks."""
    targets = [target for target in TARGETS if (REPO_ROOT / target).exists()]
    result = subprocess.run(
        [_ruff(), "check", "--no-cache", "--output-format", "concise", *targets],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=100,
    )
    assert result.returncode == 0, f"ruff found problems:\n{result.stdout}{result.stderr}"
