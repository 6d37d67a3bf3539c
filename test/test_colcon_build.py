"""colcon builds the repository against the pip underlay (tools/colcon_check.sh).

It takes about 35 s (the interface package's C/C++ build dominates), so it
runs by default; CONE_COLCON_TEST=0 skips it for quick local runs.
"""

import os
import subprocess
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.skipif(os.environ.get("CONE_COLCON_TEST", "1") == "0", reason="CONE_COLCON_TEST=0")
def test_colcon_build_and_run(ros_env):
    """colcon build --paths . msg_defs works; the installed package, messages and scripts run."""
    result = subprocess.run(["bash", str(REPO_ROOT / "tools" / "colcon_check.sh")], cwd=REPO_ROOT, env=ros_env,
                            capture_output=True, text=True, timeout=580)
    assert result.returncode == 0, f"tools/colcon_check.sh failed:\n{result.stdout}\n{result.stderr[-6000:]}"
    assert "colcon_check: OK" in result.stderr
