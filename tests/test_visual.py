"""Figures and `lcfact info`."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import DINO, FIXTURES, HOUSE

from lcfact.cli import cli

GOLDEN = Path(__file__).parent / "golden"
INFO_CASES = ["vgg-house", "vgg-rotdino-affine", "colmap-bartoszek", "colmap-bartoszek/dense/0",
              "colmap-hexgp/colmap_sparse", "colmap-hexgp/colmap_text"]


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def run(*args: str):
    return CliRunner().invoke(cli, list(args))


@pytest.mark.parametrize("path", [HOUSE, DINO, FIXTURES / "colmap-hexgp" / "colmap_text"])
def test_triangulate_plot(tmp_path, path):
    out = tmp_path / "r.png"
    res = run("triangulate", str(path), "--refine", "--plot", str(out))
    assert res.exit_code == 0, res.output
    assert png_size(out) == (1200, 400)  # 12 x 4 in at 100 dpi
    assert out.stat().st_size > 20_000


@pytest.mark.parametrize("path", [HOUSE, DINO, FIXTURES / "colmap-bartoszek"])
def test_factorize_plot(tmp_path, path):
    out = tmp_path / "c.png"
    res = run("factorize", str(path), "--plot", str(out))
    assert res.exit_code == 0, res.output
    assert png_size(out) == (800, 800)
    assert out.stat().st_size > 20_000


@pytest.mark.parametrize("suffix", [".svg", ".pdf"])
def test_vector_formats(tmp_path, suffix):
    out = tmp_path / f"r{suffix}"
    assert run("triangulate", str(HOUSE), "--plot", str(out)).exit_code == 0
    head = out.read_bytes()[:200]
    assert (b"<svg" in head or b"<?xml" in head) if suffix == ".svg" else head.startswith(
        b"%PDF")


def test_plot_errors(tmp_path, monkeypatch):
    res = run("triangulate", str(HOUSE), "--plot", str(tmp_path / "r.jpg"))
    assert res.exit_code == 2
    assert res.output.endswith("r.jpg: --plot writes .png, .svg, .pdf files, not '.jpg'\n")
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if not installed
    res = run("factorize", str(HOUSE), "--plot", str(tmp_path / "c.png"))
    assert res.exit_code == 2
    assert res.output == "Error: --plot needs matplotlib: pip install 'lcfact[plot]'\n"
    assert not (tmp_path / "c.png").exists()


@pytest.mark.parametrize("case", INFO_CASES)
def test_info_golden(case, monkeypatch):
    monkeypatch.chdir(FIXTURES.parent)
    res = run("info", f"fixtures/{case}", "--json")
    assert res.exit_code == 0
    golden = json.loads((GOLDEN / f"info_{case.replace('/', '_')}.json").read_text())
    doc = json.loads(res.output)
    doc["lcfact_version"] = golden["lcfact_version"]
    if case.startswith("vgg"):  # counts and values copied from the files: exact
        assert doc == golden
    else:  # the COLMAP ones also measure the stored errors' currency: floats to 1e-9
        spec = importlib.util.spec_from_file_location("golden_regenerate",
                                                      GOLDEN / "regenerate.py")
        assert spec is not None and spec.loader is not None
        regenerate = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = regenerate  # dataclasses look their module up
        spec.loader.exec_module(regenerate)
        assert regenerate.json_differences(golden, doc, 1e-9) == []


def test_info_counts():
    doc = json.loads(run("info", str(HOUSE), "--json").output)
    assert doc["classes"]["pinhole"] == 10 and doc["points"] == 672
    assert doc["observations"] == 2846
    assert sum(e["points"] for e in doc["track_lengths"]) == 672
    assert sum(e["length"] * e["points"] for e in doc["track_lengths"]) == 2846
    doc = json.loads(run("info", str(DINO), "--json").output)
    assert doc["classes"]["affine"] == 36 and doc["observations"] == 2651
    assert {e["length"]: e["points"] for e in doc["track_lengths"]} == {
        7: 135, 8: 84, 9: 40, 10: 24, 11: 15, 12: 14, 13: 4, 14: 2, 21: 1}
    doc = json.loads(run("info", str(FIXTURES / "colmap-bartoszek"), "--json").output)
    assert doc["observations"] == 5931 and doc["points"] == 1443
    assert len(doc["camera_models"]) == 23
    assert {m["model"] for m in doc["camera_models"]} == {"SIMPLE_RADIAL"}
    assert run("info", str(HOUSE)).exit_code == 0
