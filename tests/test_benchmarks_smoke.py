"""The benchmark scripts run (tiny sizes); their numbers are not checked here."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT

BENCH = ROOT / "tests" / "benchmarks"


def run(script: str, *args: str) -> str:
    proc = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_bench_factorize_runs():
    out = run("bench_factorize.py", "--n", "500", "--repeat", "1")
    assert "cv2.decomposeProjectionMatrix loop" in out


def test_bench_triangulate_runs():
    out = run("bench_triangulate.py", "--observations", "3000", "--subset", "50",
              "--repeat", "1")
    assert "pycolmap.triangulate_multi_view_point" in out and "end to end" in out


def test_scale_runner_runs(tmp_path):
    out = run("run.py", "--sizes", "2000,4000", "--cache", str(tmp_path), "--subset", "20",
              "--repeat", "1")
    assert "time ~ observations^" in out and "peak RSS" in out


def test_refine_rate_runs():
    out = run("refine_rate.py", "--runs", "1", str(ROOT / "fixtures" / "colmap-hexgp" /
                                                   "colmap_sparse" / "0"))
    assert "refine us/obs, compiled" in out and "| 0 | 863 |" in out
