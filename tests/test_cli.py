"""The CLI through click's CliRunner: JSON, exit codes, the exact Error: lines."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DINO, HEXGP_BIN, HOUSE, ROOT, StepRecorder

from lcfact import __version__
from lcfact.cli import cli

GOLDEN = Path(__file__).parent / "golden"


def run(*args: str, input: str | None = None):
    return CliRunner().invoke(cli, list(args), input=input)


def test_version_and_help():
    assert run("--version").output.strip() == f"lcfact, version {__version__}"
    out = run("--help").output
    assert "Exit status" in out
    for command in cli.commands:
        res = run(command, "--help")
        assert res.exit_code == 0
        assert "Example" in res.output, f"{command} --help has no example"


def test_factorize_house_json():
    res = run("factorize", str(HOUSE))
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["schema"] == "lcfact.factors/2"
    assert doc["input"] == {"path": str(HOUSE), "format": "vgg"}
    assert doc["conventions"]["mirror"] == "plus"
    assert doc["conventions"]["f_sign"] == "negative"
    assert doc["conventions"]["angle_unit"] == "radians"
    cams = doc["images"]
    assert [c["name"] for c in cams] == [f"house.{i:03d}" for i in range(10)]
    for c in cams:
        assert c["class"] == "pinhole" and c["status"] == "ok"
        assert list(c["params"]) == sorted(["f", "sigma", "tau", "u", "v", "alpha", "x_s",
                                            "y_s", "z_s", "r", "theta"])
        assert set(c["derived"]) == {"c", "d", "u_s", "v_s"}
        assert c["residual"] <= 1e-12
        assert c["image_plane_in_front"] is True
        assert c["params"]["f"] < 0


def _compare(a, b, path="$"):
    """Structural comparison: keys and strings exact, numbers to 1e-9 relative."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys differ"
        for k in a:
            _compare(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _compare(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert isinstance(b, (int, float)), path
        if "residual" in path:  # round-off, compared as a bound
            assert b <= 1e-12, path
        else:
            assert abs(a - b) <= 1e-9 * max(1.0, abs(a)), f"{path}: {a} != {b}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def test_golden_house_json():
    """Golden file compared structurally (numbers to 1e-9 relative, residuals <= 1e-12)."""
    res = run("factorize", "fixtures/vgg-house", "--krt")
    golden = json.loads((GOLDEN / "house_factors.json").read_text())
    doc = json.loads(res.output)
    doc["lcfact_version"] = golden["lcfact_version"]
    _compare(golden, doc)


def test_factorize_affine_and_krt_keys():
    doc = json.loads(run("factorize", str(DINO), "--krt", "--matrices").output)
    c = doc["images"][0]
    assert c["class"] == "affine" and c["image_plane_in_front"] is None
    assert list(c["params"]) == sorted(["u", "v", "sigma", "tau", "rho", "alpha", "theta",
                                        "r"])
    assert "krt" not in c
    assert {"0_parallel_projection", "three2two", "two2three"} <= set(c["matrices"])
    doc = json.loads(run("factorize", str(HEXGP_BIN), "--krt", "--matrices").output)
    k = doc["images"][0]["krt"]
    assert np.allclose(np.linalg.det(k["R"]), 1)
    assert k["rq_difference"]["K"] <= 1e-10 and k["rq_difference"]["R"] <= 1e-10
    assert set(doc["images"][0]["matrices"]) >= {
        "1_central_projection", "2_reflection", "3_cutting", "4_translation", "5_rotation",
        "6_scaling", "7_shearing", "8_translation", "three2two", "two2three"}


def test_stdin_and_output_file(tmp_path):
    text = (HOUSE / "3D" / "house.000.P").read_text()
    res = run("factorize", "-", input=text)
    assert res.exit_code == 0
    doc = json.loads(res.output)
    assert doc["images"][0]["name"] == "stdin"
    out = tmp_path / "f.json"
    res = run("factorize", str(HOUSE), "-o", str(out))
    assert res.exit_code == 0 and res.output == ""
    assert json.loads(out.read_text())["summary"]["images"] == 10
    assert [p.name for p in tmp_path.iterdir()] == ["f.json"]  # no temp file left


def test_some_invalid_exit_1(tmp_path):
    f = tmp_path / "cams.txt"
    f.write_text("# good\n800 0 320 1\n0 800 240 2\n0 0 1 3\n\n# rank2\n1 0 0 0\n0 1 0 0\n"
                 "1 1 0 0\n")
    res = run("factorize", str(f))
    assert res.exit_code == 1
    doc = json.loads(res.output)
    bad = doc["images"][1]
    assert bad["status"] == "invalid" and bad["params"] is None
    assert bad["error"].startswith("rank P < 3")
    assert doc["summary"]["classes"]["invalid"] == 1
    res = run("factorize", str(f), "--table")
    assert res.exit_code == 1 and "rank P < 3" in res.output


def test_minus_mirror_refusal_exit_1(tmp_path):
    f = tmp_path / "cams.txt"
    f.write_text("800 0 320 10\n0 800 240 20\n0 0 1 5\n")
    res = run("factorize", str(f), "--mirror", "minus")
    assert res.exit_code == 1
    c = json.loads(res.output)["images"][0]
    assert c["status"] == "refused" and c["class"] == "pinhole"
    assert "mirror 'minus' is undefined" in c["error"]


@pytest.mark.parametrize("content,message", [
    ("1 2 3 4\n5 6 7 8 9\n", "Error: {f}:2: expected 4 numbers (one row of a 3x4 matrix), "
                             "found 5 tokens"),
    ("1 2 3 4\n5 six 7 8\n1 2 3 4\n", "Error: {f}:2: expected a number, found 'six'"),
    ("1 2 3 4\n5 6 7 8\n1 2 NaN 4\n", "Error: {f}:3: expected a finite number, found 'NaN'"),
])
def test_bad_files_exit_2_one_line(tmp_path, content, message):
    f = tmp_path / "bad.txt"
    f.write_text(content)
    out = tmp_path / "out.json"
    res = run("factorize", str(f), "-o", str(out))
    assert res.exit_code == 2
    assert res.output == message.format(f=f) + "\n"
    assert not out.exists()


def test_missing_file_and_unknown_format(tmp_path):
    res = run("factorize", str(tmp_path / "nope.txt"))
    assert res.exit_code == 2
    assert res.output == f"Error: {tmp_path / 'nope.txt'}: no such file or directory\n"
    (tmp_path / "d").mkdir()
    res = run("factorize", str(tmp_path / "d"))
    assert res.exit_code == 2
    assert res.output.startswith(f"Error: {tmp_path / 'd'}: unrecognised input folder: tried "
                                 "colmap")
    res = run("factorize", str(HOUSE), "--format", "jpeg")
    assert res.exit_code == 2 and "Invalid value for '--format'" in res.output


def test_output_file_kept_on_failure(tmp_path):
    out = tmp_path / "f.json"
    out.write_text("previous")
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2\n")
    assert run("factorize", str(bad), "-o", str(out)).exit_code == 2
    assert out.read_text() == "previous"


def test_python_m_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("x\n")
    proc = subprocess.run([sys.executable, "-m", "lcfact", "factorize", str(bad)],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        f"Error: {bad}:1: expected 4 numbers (a matrix row) or 12 numbers (a whole camera), "
        "found 1 token"]


def test_core_imports_no_cli_or_pycolmap():
    code = ("import sys, lcfact.geometry.factorize, lcfact.geometry.factors, lcfact.geometry.krt; "
            "print(sorted(m for m in ('click', 'rich', 'pycolmap') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout
    assert out.strip() == "[]"


def test_progress_on_a_terminal_only(monkeypatch):
    """On a terminal, stderr shows each step with its elapsed time; elsewhere nothing."""
    import io

    import rich.console

    from lcfact.reports import render

    buf = io.StringIO()
    real = rich.console.Console
    monkeypatch.setattr(render, "Console",
                        lambda **k: real(file=buf, force_terminal=True, width=100))
    with render.Steps() as step:
        step("reading")
        step("factorizing")
        step("reading the models", 4)  # a step of known size: its count, bar and time left
        step.advance(3)
        assert step.progress is not None
        step.progress.refresh()
    out = buf.getvalue()
    assert "lcfact: reading" in out and "lcfact: factorizing" in out and "0:00:00" in out
    assert "3/4" in out and "-:--:--" in out  # the count; the time left (pulsing: unknown)
    monkeypatch.setattr(render, "Console", lambda **k: real(file=io.StringIO()))
    with render.Steps() as step:
        step("reading")
        assert step.progress is None


def test_progress_counts_bytes_and_tells_notes(monkeypatch):
    """A step in bytes counts MiB; a note is printed above the bars and stays."""
    import io

    import rich.console

    from lcfact import progress
    from lcfact.reports import render

    buf = io.StringIO()
    real = rich.console.Console
    monkeypatch.setattr(render, "Console",
                        lambda **k: real(file=buf, force_terminal=True, width=120))
    with render.Steps() as step, progress.shown(step):
        step("reading", 3 << 20, progress.BYTES)
        step.advance(1 << 20)
        progress.note("compiling")
        assert step.progress is not None
        step.progress.refresh()
    out = buf.getvalue()
    assert "1.0/3.0 MiB" in out and "lcfact: compiling" in out
    progress.note("nobody shows this")  # outside shown(): nothing, no error


def test_writing_a_model_counts_its_files(tmp_path):
    """filter and convert tell the files of the model as they are written."""
    from lcfact.io.colmap.parse import read_model
    from lcfact.io.colmap.write import write_colmap

    model = read_model(HEXGP_BIN)

    rec = StepRecorder()
    write_colmap(model, model.point_xyz, model.point_error, tmp_path / "m", binary=True,
                 step=rec)
    files = sorted(p.name for p in (tmp_path / "m").iterdir() if not p.name.startswith("."))
    assert rec.steps == [["writing (files)", len(files), len(files)]]
    assert "rigs.bin" in files and "frames.bin" in files


def test_counts_are_worded_in_the_singular_too(tmp_path):
    """"1 image", never "1 images": a one-camera list's table title and a points3D.bin cut in
    its only record."""
    f = tmp_path / "cams.txt"
    f.write_text("800 0 320 1\n0 800 240 2\n0 0 1 3\n")
    out = run("factorize", str(f), "--table").output
    assert "1 image)" in out and "1 images" not in out
    d = tmp_path / "m"
    d.mkdir()
    for name in ("cameras.bin", "images.bin"):
        (d / name).write_bytes((HEXGP_BIN / name).read_bytes())
    data = (HEXGP_BIN / "points3D.bin").read_bytes()
    one = bytearray(data[:8 + 51 + 8])  # one point of a track of 1, its element cut
    one[:8] = (1).to_bytes(8, "little")
    one[8 + 43:8 + 51] = (1).to_bytes(8, "little")
    (d / "points3D.bin").write_bytes(bytes(one[:8 + 51 + 4]))
    res = run("info", str(d), "--json")
    assert res.exit_code == 2
    assert "(record 1 of 1) needs 59 bytes (a track of 1 element), found 55" in res.stderr
