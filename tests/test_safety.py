"""The safety promises: no output lands on the input, gates never crash, models are never
left half-written, and a folder of several models is never read as one of them silently."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import BARTOSZEK, FIXTURES, HOUSE, ROOT

from lcfact.cli import cli
from lcfact.io.outputs import MARKER


def run(*args: str):
    return CliRunner().invoke(cli, list(args))


def digest(root: Path) -> dict[str, str]:
    """Every file under ``root`` (or ``root`` itself) and the hash of its bytes."""
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A scratch folder with a COLMAP model (sparse/0), camera files, symlinks to each and a
    hard link."""
    shutil.copytree(BARTOSZEK, tmp_path / "sparse" / "0")
    shutil.copy(HOUSE / "3D" / "house.000.P", tmp_path / "cams.P")
    shutil.copy(HOUSE / "3D" / "house.000.P", tmp_path / "cams.svg")  # a camera list
    (tmp_path / "link").symlink_to("sparse/0")
    (tmp_path / "cams-link.P").symlink_to("cams.P")
    os.link(tmp_path / "cams.P", tmp_path / "cams-hard.P")
    monkeypatch.chdir(tmp_path)
    return tmp_path


# ------------------------------------------------------------------------------ gates


@pytest.fixture
def one_view_house(tmp_path):
    """The Model House with every track cut to its first view: nothing can triangulate."""
    d = tmp_path / "house"
    shutil.copytree(HOUSE, d)
    nview = d / "2D" / "house.nview-corners"
    rows = []
    for line in nview.read_text().splitlines():
        tokens = line.split()
        first = next(i for i, t in enumerate(tokens) if t != "*")
        rows.append(" ".join(t if i == first else "*" for i, t in enumerate(tokens)))
    nview.write_text("\n".join(rows) + "\n")
    return d


def test_gates_with_nothing_triangulated(one_view_house, tmp_path):
    report = tmp_path / "r.json"
    res = run("triangulate", str(one_view_house), "--max-mean-error", "1", "--max-rms-error",
              "2", "--fail-if-worse", "0.1", "--report", str(report))
    assert res.exit_code == 1
    assert "Traceback" not in res.output
    nothing = ("no triangulated observations (0 of 672 points triangulated; status "
               "too_few_views 672)")
    lines = res.stderr.splitlines()
    assert lines[0] == f"Gate failed: --max-mean-error 1: {nothing}"
    assert lines[1] == f"Gate failed: --max-rms-error 2: {nothing}"
    # the input has points: --fail-if-worse says so instead of claiming it has none
    assert lines[2].startswith(f"Gate failed: --fail-if-worse 0.1: {nothing} (the input's "
                               "points: mean 0.40")
    gates = json.loads(report.read_text())["gates"]
    assert [(g["name"], g["passed"], g["value"]) for g in gates] == [
        ("max_mean_error", False, None), ("max_rms_error", False, None),
        ("fail_if_worse", False, None)]


def test_every_failing_gate_is_printed_and_reported(tmp_path):
    report = tmp_path / "r.json"
    res = run("triangulate", str(HOUSE), "--max-mean-error", "0.1", "--max-rms-error", "10",
              "--fail-if-worse", "0", "--report", str(report), "--json")
    assert res.exit_code == 1
    assert res.stderr.splitlines() == [
        "Gate failed: symmedian mean reprojection error 0.373983 px > --max-mean-error 0.1 px",
        "Gate failed: symmedian mean reprojection error 0.373983 px exceeds the original "
        "points' 0.372121 px by more than 0 px",
    ]
    doc = json.loads(res.stdout)
    assert doc == json.loads(report.read_text())
    by_name = {g["name"]: g for g in doc["gates"]}
    assert set(by_name) == {"max_mean_error", "max_rms_error", "fail_if_worse"}
    rep = doc["reprojection"]
    assert by_name["max_mean_error"] == {
        "name": "max_mean_error", "flag": "--max-mean-error", "threshold": 0.1,
        "value": rep["symmedian"]["mean"], "passed": False,
        "reason": "symmedian mean reprojection error 0.373983 px > --max-mean-error 0.1 px"}
    assert by_name["max_rms_error"]["passed"] and by_name["max_rms_error"]["reason"] is None
    assert by_name["max_rms_error"]["value"] == rep["symmedian"]["rms"]
    assert by_name["fail_if_worse"]["value"] == pytest.approx(
        rep["symmedian"]["mean"] - rep["original"]["mean"], rel=1e-12)
    assert run("triangulate", str(HOUSE), "--json").exit_code == 0
    assert json.loads(run("triangulate", str(HOUSE), "--json").stdout)["gates"] == []


def test_fail_if_worse_without_input_points(tmp_path):
    d = tmp_path / "house"
    shutil.copytree(HOUSE, d)
    (d / "3D" / "house.p3d").unlink()
    res = run("triangulate", str(d), "--fail-if-worse", "0.1")
    assert res.exit_code == 1
    assert res.stderr == ("Gate failed: --fail-if-worse needs the input's own 3D points, and "
                          "it has none\n")


@pytest.mark.parametrize("flag", ["--max-mean-error", "--max-rms-error", "--fail-if-worse"])
@pytest.mark.parametrize("value", ["nan", "-1", "inf", "-inf", "-0.001"])
def test_thresholds_are_finite_and_non_negative(flag, value, tmp_path):
    report = tmp_path / "r.json"
    res = run("triangulate", str(HOUSE), flag, value, "--report", str(report))
    assert res.exit_code == 2
    assert res.stdout == ""
    shown = f"{float(value):g}"
    assert res.stderr == f"Error: {flag} {shown}: expected a finite number >= 0 (pixels)\n"
    assert not report.exists()


def test_zero_threshold_is_accepted():
    assert run("triangulate", str(HOUSE), "--max-rms-error", "0").exit_code == 1
    assert run("triangulate", str(HOUSE), "--refine", "--fail-if-worse", "0").exit_code == 0


# ------------------------------------------------------------------------------ outputs


POINTED_AT_INPUT = [
    # (command and arguments, the input that must stay intact, expected error)
    (["factorize", "cams.P", "-o", "cams.P"], "cams.P",
     "-o cams.P: is an input of this run (cams.P); choose another file"),
    (["factorize", "cams.P", "-o", "./cams.P/"], "cams.P",
     "-o ./cams.P/: is an input of this run (cams.P); choose another file"),
    (["factorize", "cams.P", "-o", "sparse/../cams.P"], "cams.P",
     "-o sparse/../cams.P: is an input of this run (cams.P); choose another file"),
    (["factorize", "cams-link.P", "-o", "cams.P"], "cams.P",
     "-o cams.P: is an input of this run (cams-link.P); choose another file"),
    (["factorize", "cams.P", "-o", "cams-link.P"], "cams.P",
     "-o cams-link.P: is an input of this run (cams.P); choose another file"),
    (["factorize", "cams.P", "-o", "cams-hard.P"], "cams.P",
     "-o cams-hard.P: is an input of this run (cams.P); choose another file"),
    (["factorize", "cams.svg", "--plot", "./cams.svg"], "cams.svg",
     "--plot ./cams.svg: is an input of this run (cams.svg); choose another file"),
    (["factorize", "sparse/0", "-o", "sparse/0/cameras.bin"], "sparse",
     "-o sparse/0/cameras.bin: is an input of this run (sparse/0/cameras.bin); choose "
     "another file"),
    (["factorize", "sparse/0", "-o", "sparse/0/"], "sparse",
     "-o sparse/0/: is a folder; expected a file name"),
    (["triangulate", "sparse/0", "--output", "sparse/0"], "sparse",
     "--output sparse/0: is the folder this run reads (sparse/0); choose another folder"),
    (["triangulate", "sparse", "--output", "sparse/0/"], "sparse",
     "--output sparse/0/: is the folder this run reads (sparse/0); choose another folder"),
    (["triangulate", "sparse/0", "--output", "link", "--overwrite"], "sparse",
     "--output link: is the folder this run reads (sparse/0); choose another folder"),
    (["triangulate", "link", "--output", "sparse/0"], "sparse",
     "--output sparse/0: is the folder this run reads (link); choose another folder"),
    (["triangulate", "sparse/0", "--output", "sparse", "--overwrite"], "sparse",
     "--output sparse: holds the folder this run reads (sparse/0); choose another folder"),
    (["triangulate", "sparse/0", "--output", ".", "--overwrite"], "sparse",
     "--output .: holds the folder this run reads (sparse/0); choose another folder"),
    (["triangulate", "sparse/0", "--output", "sparse/../sparse/0"], "sparse",
     "--output sparse/../sparse/0: is the folder this run reads (sparse/0); choose another "
     "folder"),
    (["triangulate", "sparse/0", "--report", "sparse/0/points3D.bin"], "sparse",
     "--report sparse/0/points3D.bin: is an input of this run (sparse/0/points3D.bin); choose "
     "another file"),
    (["triangulate", "sparse/0", "--ply", "link/images.bin"], "sparse",
     "--ply link/images.bin: is an input of this run (sparse/0/images.bin); choose another "
     "file"),
    (["triangulate", "sparse/0", "--p3d", "sparse/0/cameras.bin/"], "sparse",
     "--p3d sparse/0/cameras.bin/: is an input of this run (sparse/0/cameras.bin); choose "
     "another file"),
]


@pytest.mark.parametrize("args, keep, error", POINTED_AT_INPUT,
                         ids=[" ".join(a) for a, _, _ in POINTED_AT_INPUT])
def test_output_on_the_input_is_refused(work, args, keep, error):
    before = digest(work / keep)
    res = run(*args)
    assert res.exit_code == 2, res.output
    assert res.stdout == ""
    assert res.stderr == f"Error: {error}\n"
    assert digest(work / keep) == before
    assert sorted(p.name for p in work.iterdir()) == ["cams-hard.P", "cams-link.P", "cams.P",
                                                       "cams.svg", "link", "sparse"]


def test_subprocess_refusal_has_no_traceback(work):
    """The same refusal from the installed entry point, as a pipeline would see it."""
    before = digest(work / "sparse")
    res = subprocess.run([sys.executable, "-m", "lcfact", "triangulate", "sparse/0", "--output",
                          "sparse/0/"], capture_output=True, text=True, cwd=work)
    assert res.returncode == 2
    assert res.stderr == ("Error: --output sparse/0/: is the folder this run reads (sparse/0); "
                          "choose another folder\n")
    assert digest(work / "sparse") == before


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX shell")
def test_closed_standard_input_is_refused(tmp_path):
    """``lcfact factorize - <&-``: standard input closed is one line and exit 2."""
    res = subprocess.run(["sh", "-c", 'exec "$0" -m lcfact factorize - <&-', sys.executable],
                         capture_output=True, text=True, cwd=tmp_path)
    assert (res.returncode, res.stderr) == (2, "Error: -: standard input is closed\n")


def test_non_empty_folder_needs_overwrite(work):
    foreign = work / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    res = run("triangulate", "sparse/0", "--output", "mine")
    assert res.exit_code == 2
    assert res.stderr == ("Error: --output mine: the folder holds files that are not an lcfact "
                          "model; choose a new folder, or pass --overwrite to replace it "
                          "whole\n")
    assert (foreign / "notes.txt").read_text() == "keep me"
    # an empty folder, and lcfact's own output, need no flag
    (work / "empty").mkdir()
    assert run("triangulate", "sparse/0", "--output", "empty").exit_code == 0
    assert (work / "empty" / MARKER).is_file()
    assert run("triangulate", "sparse/0", "--output", "empty", "--output-type",
               "txt").exit_code == 0
    assert sorted(p.name for p in (work / "empty").iterdir()) == [
        MARKER, "cameras.txt", "images.txt", "points3D.txt"]
    # a file added to lcfact's output makes it foreign again
    (work / "empty" / "notes.txt").write_text("mine")
    assert run("triangulate", "sparse/0", "--output", "empty").exit_code == 2
    res = run("triangulate", "sparse/0", "--output", "mine", "--overwrite")
    assert res.exit_code == 0
    assert sorted(p.name for p in foreign.iterdir()) == [
        MARKER, "cameras.bin", "images.bin", "points3D.bin"]
    marker = json.loads((foreign / MARKER).read_text())
    assert marker["schema"] == "lcfact.model/1"


# ------------------------------------------------------------------------------ several models


@pytest.fixture
def two_models(tmp_path):
    shutil.copytree(BARTOSZEK, tmp_path / "proj" / "sparse" / "0")
    shutil.copytree(ROOT / "fixtures" / "colmap-hexgp" / "colmap_sparse" / "0",
                    tmp_path / "proj" / "sparse" / "1")
    return tmp_path / "proj"


@pytest.mark.parametrize("sub", ["", "sparse"])
def test_several_models_are_named(two_models, sub, monkeypatch):
    monkeypatch.chdir(two_models.parent)
    given = "proj" + (f"/{sub}" if sub else "")
    for command in ("triangulate", "factorize"):
        res = run(command, given)
        assert res.exit_code == 2
        assert res.stderr == ("Error: proj/sparse: 2 COLMAP models here (proj/sparse/0, "
                              "proj/sparse/1); give one of them as INPUT, e.g. proj/sparse/0\n")


def test_info_lists_every_model(two_models, monkeypatch):
    monkeypatch.chdir(two_models.parent)
    res = run("info", "proj/sparse", "--json")
    assert res.exit_code == 0
    doc = json.loads(res.stdout)
    assert doc["schema"] == "lcfact.info-models/2"  # its own schema: another shape
    models = doc["models"]
    assert [m["input"]["path"] for m in models] == ["proj/sparse/0", "proj/sparse/1"]
    for m in models:  # each entry is that model's own info
        alone = json.loads(run("info", m["input"]["path"], "--json").stdout)
        assert m == alone
    assert [m["points"] for m in models] == [1443, 214]
    table = run("info", "proj", "--table").stdout
    assert "2 COLMAP models" in table and "proj/sparse/1" in table


# ------------------------------------------------------------------------------ SIGKILL


def _model_complete(d: Path, points: int) -> bool:
    from lcfact import read_scene

    scene = read_scene(str(d))
    return scene.num_tracks == points and (d / MARKER).is_file()


def _temporaries(parent: Path) -> list[Path]:
    return [p for p in parent.iterdir() if p.name.startswith(".out.")]


# the moments of a write, each as what is on disk when the kill comes
_STAGES = {
    "temporary folder made": lambda tmp: True,
    "images being written": lambda tmp: any(p.name.startswith("images") for p in tmp.iterdir()),
    "points being written": lambda tmp: any(p.name.startswith("points3D")
                                            for p in tmp.iterdir()),
    "marker written, before the rename": lambda tmp: (tmp / MARKER).exists(),
}


@pytest.mark.parametrize("encoding", ["txt", "bin"])
def test_sigkill_never_leaves_a_partial_model(tmp_path, encoding):
    """SIGKILL a real ``lcfact triangulate --output`` at several moments of its write, into a
    new folder and over an earlier output: the folder is then absent or a complete model."""
    sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
    from synth import write_model

    from lcfact import read_scene

    model = write_model(tmp_path / "in", 100_000, "SIMPLE_RADIAL")
    points = read_scene(str(model)).num_tracks
    out = tmp_path / "out"
    command = [sys.executable, "-m", "lcfact", "triangulate", str(model), "--output", str(out),
               "--output-type", encoding, "--json"]
    env = {**os.environ, "LCFACT_NO_JIT": "1"}
    hits = []
    for previous in (False, True):
        for stage, reached in _STAGES.items():
            if previous and not out.exists():
                assert subprocess.run(command, env=env, capture_output=True).returncode == 0
            proc = subprocess.Popen(command, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL, env=env)
            while proc.poll() is None:  # poll as fast as we can for the stage
                tmps = [t for t in _temporaries(tmp_path) if not t.name.startswith(".out.old")]
                try:
                    if tmps and reached(tmps[0]):
                        proc.send_signal(signal.SIGKILL)
                        hits.append((previous, stage))
                        break
                except FileNotFoundError:  # renamed into place meanwhile
                    pass
            proc.wait(timeout=60)
            if out.exists():  # absent is allowed: a kill between the renames of a swap
                assert _model_complete(out, points), (previous, stage)
            for t in _temporaries(tmp_path):  # what a kill leaves: hidden temporary folders
                shutil.rmtree(t)
            if not previous and out.exists():
                shutil.rmtree(out)
    assert len(hits) >= 4, hits  # the later moments are short: a kill may come too late


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_exits_130_with_no_traceback_and_no_partial_output(tmp_path):
    """SIGINT (Ctrl-C) to a real ``lcfact triangulate --refine`` at once and later (as it
    reads, then refining or writing): exit status 130 (not 1, a failed gate's), ``Aborted!``
    on stderr, no traceback, and no temporary or half-written output left (a model finished
    before the interrupt is complete)."""
    sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
    from synth import write_model

    from lcfact import read_scene

    model = write_model(tmp_path / "in", 300_000, "OPENCV", per_image=True, images=300)
    points = read_scene(str(model)).num_tracks
    # the console script, saying "ready" once the command runs (lcfact's handling around it)
    entry = ("import sys, click; from lcfact import cli; invoke = click.Group.invoke\n"
             "def ready(self, ctx):\n"
             "    print('ready', file=sys.stderr, flush=True)\n"
             "    return invoke(self, ctx)\n"
             "click.Group.invoke = ready; cli.main(sys.argv[1:])")
    out = tmp_path / "out"
    command = [sys.executable, "-c", entry, "triangulate", str(model), "--refine",
               "--output", str(out), "--ply", str(tmp_path / "p.ply"), "--json"]
    env = {**os.environ, "LCFACT_NO_JIT": "1"}
    for delay in (0.0, 0.3):
        for _ in range(3):
            proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    env=env, text=True)
            assert proc.stderr is not None and proc.stderr.readline() == "ready\n"
            time.sleep(delay)
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=60)
            # CPython drops an interrupt that lands in a callback of its import machinery
            # ("Exception ignored in ...", and the run goes on): about 1 in 100 at once
            if not ("Exception ignored" in stderr and "KeyboardInterrupt" in stderr):
                break
            shutil.rmtree(out, ignore_errors=True)  # what that run wrote
            (tmp_path / "p.ply").unlink(missing_ok=True)
        assert proc.returncode == 130, (delay, proc.returncode, stderr)
        assert stderr == "\nAborted!\n", stderr
        assert stdout == ""
        left = {p.name for p in tmp_path.iterdir()} - {"in"}
        assert left <= {"out", "p.ply"}, left  # no temporary
        if "p.ply" in left:  # written after the model
            assert "out" in left
        if "out" in left:
            assert _model_complete(out, points)
            shutil.rmtree(out)
        (tmp_path / "p.ply").unlink(missing_ok=True)


# ------------------------------------------------------------------------------ more refusals


def test_outputs_inside_the_model_folder_are_refused(work):
    res = run("triangulate", "sparse/0", "--output", "o1", "--ply", "o1/points3D.bin")
    assert res.exit_code == 2
    assert res.stderr == ("Error: --output o1: would hold the file of --ply (points3D.bin); "
                          "write it outside the model folder\n")
    res = run("triangulate", "sparse/0", "--output", "o3", "--report", "o3/r.json")
    assert res.exit_code == 2 and "would hold the file of --report" in res.stderr
    assert not (work / "o1").exists() and not (work / "o3").exists()


def test_dash_is_stdout_only_for_o(work):
    res = run("triangulate", "sparse/0", "--report", "-", "--ply", "-")
    assert res.exit_code == 2
    assert res.stderr == "Error: --ply -: also named by --report\n"


@pytest.mark.parametrize("where", [".", "", "../sub", "../sub/"])
def test_output_never_replaces_the_current_folder(work, where, monkeypatch):
    (work / "sub").mkdir()
    monkeypatch.chdir(work / "sub")
    res = run("triangulate", str(work / "sparse" / "0"), "--output", where, "--overwrite")
    assert res.exit_code == 2
    assert "is the current folder or one of its parents" in res.stderr
    assert sorted(p.name for p in (work / "sub").iterdir()) == []


def test_output_through_a_symlink_replaces_the_folder_it_names(work):
    (work / "foreign").mkdir()
    (work / "foreign" / "notes.txt").write_text("old")
    (work / "flink").symlink_to("foreign")
    assert run("triangulate", "sparse/0", "--output", "flink").exit_code == 2
    assert run("triangulate", "sparse/0", "--output", "flink", "--overwrite").exit_code == 0
    assert (work / "flink").is_symlink()
    assert sorted(p.name for p in (work / "foreign").iterdir()) == [
        MARKER, "cameras.bin", "images.bin", "points3D.bin"]


def test_file_output_through_a_symlink_writes_its_target(work):
    (work / "real.json").write_text("{}")
    (work / "jlink.json").symlink_to("real.json")
    assert run("factorize", "cams.P", "-o", "jlink.json").exit_code == 0
    assert (work / "jlink.json").is_symlink()
    assert json.loads((work / "real.json").read_text())["schema"] == "lcfact.factors/2"


def test_special_files_are_written_in_place(work):
    """A FIFO (like /dev/null, a special file) is written into, never replaced."""
    import threading

    fifo = work / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    res = run("factorize", "cams.P", "-o", str(fifo))
    reader.join(timeout=30)
    assert res.exit_code == 0
    assert fifo.is_fifo()
    assert json.loads(got[0])["schema"] == "lcfact.factors/2"


@pytest.mark.parametrize("kind", ["loop", "long"])
def test_unresolvable_outputs_are_one_line(work, kind):
    if kind == "loop":
        (work / "loop1").symlink_to("loop2")
        (work / "loop2").symlink_to("loop1")
        name = "loop1"
    else:
        name = "a" * 300
    for args in (["--ply", name], ["--output", name], ["--report", f"{name}/x.json"]):
        res = run("triangulate", "sparse/0", *args)
        assert res.exit_code == 2, args
        assert res.stderr.startswith(f"Error: {args[0]} {args[1]}: ")
        assert len(res.stderr.splitlines()) == 1 and "Traceback" not in res.output


def test_os_errors_while_writing_are_one_line(work):
    res = subprocess.run([sys.executable, "-m", "lcfact", "factorize", "cams.P", "-o",
                          "/proc/lcfact-test.json"], capture_output=True, text=True, cwd=work)
    assert res.returncode == 2
    assert len(res.stderr.splitlines()) == 1 and res.stderr.startswith("Error: ")
    assert "Traceback" not in res.stderr


def test_standard_input_is_an_input(work):
    before = (work / "cams.P").read_bytes()
    with open(work / "cams.P", "rb") as stdin:
        res = subprocess.run([sys.executable, "-m", "lcfact", "factorize", "-", "-o", "cams.P"],
                             stdin=stdin, capture_output=True, text=True, cwd=work)
    assert res.returncode == 2
    assert res.stderr == ("Error: -o cams.P: is an input of this run (standard input); choose "
                          "another file\n")
    assert (work / "cams.P").read_bytes() == before


def test_negative_zero_threshold_is_zero(tmp_path):
    res = run("triangulate", str(HOUSE), "--max-rms-error", "-0", "--json")
    gate = json.loads(res.stdout)["gates"][0]
    assert gate["threshold"] == 0 and str(gate["threshold"]) == "0.0"
    assert "-0" not in res.stderr


def test_warning_on_unfactored_cameras_survives_a_failed_gate(tmp_path):
    d = tmp_path / "house"
    shutil.copytree(HOUSE, d)
    (d / "3D" / "house.000.P").write_text("1 0 0 0\n0 1 0 0\n1 1 0 0\n")  # rank 2: invalid
    res = run("triangulate", str(d), "--max-mean-error", "0.0001")
    assert res.exit_code == 1
    lines = res.stderr.splitlines()
    assert lines[0].startswith("Gate failed: ")
    assert lines[-1] == ("Warning: no LC factors for 1 image; their observations were not "
                         "used")


def test_an_incomplete_sibling_model_is_named(two_models, monkeypatch):
    monkeypatch.chdir(two_models.parent)
    (two_models / "sparse" / "1" / "images.bin").unlink()  # without points3D: poses only
    res = run("triangulate", "proj")
    assert res.exit_code == 2
    assert res.stderr.startswith("Error: proj/sparse: 2 COLMAP models here (proj/sparse/0, "
                                 "proj/sparse/1)")
    listed = run("info", "proj", "--json")
    assert listed.exit_code == 1  # listed, and CI sees a model it cannot read
    doc = json.loads(listed.stdout)
    assert doc["models"][0]["points"] == 1443
    assert doc["models"][1] == {
        "input": {"path": "proj/sparse/1", "format": "colmap"},
        "error": "proj/sparse/1: incomplete COLMAP model: found cameras.bin, points3D.bin; a "
                 "model needs cameras and images (and points3D, if it has points), all .bin or "
                 "all .txt"}
    assert "unreadable" in run("info", "proj", "--table").stdout


def test_model_output_creates_missing_parents(tmp_path):
    """``-o sparse/0`` works as ``mkdir -p`` would; a parent that is a file is refused."""
    out = tmp_path / "project" / "sparse" / "0"
    res = CliRunner().invoke(cli, ["convert", str(FIXTURES / "bundler-kermit"), "-o", str(out),
                                   "--json"])
    assert res.exit_code == 0, res.output
    assert (out / "points3D.bin").is_file()
    (tmp_path / "f").write_text("x")
    res = CliRunner().invoke(cli, ["convert", str(FIXTURES / "bundler-kermit"), "-o",
                                   str(tmp_path / "f" / "m")])
    assert res.exit_code == 2 and "is a file, not a folder" in res.stderr
