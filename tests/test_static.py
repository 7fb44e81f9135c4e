"""The package stays mypy --strict clean and ruff clean (configured in pyproject.toml)."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from conftest import ROOT


@pytest.mark.parametrize("tool,args", [("mypy", ["lcfact"]), ("ruff", ["check", "lcfact",
                                                                      "tests"])])
def test_static_check(tool, args):
    if shutil.which(tool, path=str(ROOT / ".venv" / "bin")) is None and \
            shutil.which(tool) is None:
        pytest.skip(f"{tool} is not installed")
    proc = subprocess.run([sys.executable, "-m", tool, *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
