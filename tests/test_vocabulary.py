"""Issue 15: one vocabulary, the same flags in every command, ``info`` as model_analyzer.

The README's flag table and vocabulary against the CLI; ``info --json`` against pycolmap on
every COLMAP fixture; poses-only models; the stored-error currency of a 6-digit text model;
the output mode (tables on a terminal, JSON elsewhere); the README's transcripts.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
from pathlib import Path

import click
import numpy as np
import pycolmap
import pytest
from click.testing import CliRunner
from conftest import BARTOSZEK, COLMAP_MODELS, DINO, FIXTURES, HEXGP_BIN, HEXGP_TXT, HOUSE, ROOT

from lcfact.cli import cli

README = (ROOT / "README.md").read_text()
_spec = importlib.util.spec_from_file_location("readme_regenerate",
                                               ROOT / "tests" / "readme" / "regenerate.py")
assert _spec is not None and _spec.loader is not None
readme = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(readme)


def run(*args: str, env: dict[str, str] | None = None):
    return CliRunner().invoke(cli, list(args), env=env)


def json_of(*args: str) -> dict:
    res = run(*args)
    assert res.exit_code in (0, 1), res.output
    return json.loads(res.stdout)


# ------------------------------------------------------------------------ test models


NUMBER = re.compile(r"-?\d+\.\d*(?:[eE][-+]?\d+)?|-?\d+[eE][-+]?\d+")


def six_digit_model(source: Path, folder: Path) -> Path:
    """``source`` written as a text model whose every non-integer number has 6 significant
    digits (``%.6g``), as COLMAP's text writer did before it wrote 17."""
    folder.mkdir()
    pycolmap.Reconstruction(str(source)).write_text(str(folder))
    for f in folder.glob("*.txt"):
        lines = [line if line.startswith("#") else
                 NUMBER.sub(lambda m: f"{float(m.group()):.6g}", line)
                 for line in f.read_text().splitlines()]
        f.write_text("\n".join(lines) + "\n")
    return folder


def model_with_unused_camera(folder: Path) -> Path:
    """hexgp's text model with a second camera that no image uses."""
    shutil.copytree(HEXGP_TXT, folder)
    with (folder / "cameras.txt").open("a") as f:
        f.write("7 PINHOLE 640 480 500 500 320 240\n")
    return folder


@pytest.fixture(scope="module")
def extra_models(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("models")
    return {"bartoszek-6-digits": six_digit_model(BARTOSZEK, tmp / "six"),
            "hexgp-unused-camera": model_with_unused_camera(tmp / "unused")}


# ------------------------------------------------------------------------ info vs pycolmap


@pytest.mark.parametrize("name", [*(str(m.relative_to(FIXTURES)) for m in COLMAP_MODELS),
                                  "bartoszek-6-digits", "hexgp-unused-camera"])
def test_info_equals_pycolmap(name, extra_models):
    model = extra_models.get(name, FIXTURES / name)
    doc = json_of("info", str(model), "--json")
    rec = pycolmap.Reconstruction(str(model))
    assert doc["schema"] == "lcfact.info/2"
    assert doc["cameras"] == rec.num_cameras()
    assert doc["images"] == rec.num_images()
    assert doc["registered_images"] == rec.num_reg_images()
    assert doc["points"] == rec.num_points3D()
    assert doc["observations"] == rec.compute_num_observations()
    assert doc["rigs"] == rec.num_rigs()
    assert doc["frames"] == rec.num_frames()
    assert doc["registered_frames"] == rec.num_reg_frames()
    for key, value in (("mean_track_length", rec.compute_mean_track_length()),
                       ("mean_observations_per_image",
                        rec.compute_mean_observations_per_reg_image()),
                       ("mean_reprojection_error", rec.compute_mean_reprojection_error())):
        assert doc[key] == pytest.approx(value, rel=1e-12), key
    used = {rec.images[i].camera_id for i in rec.reg_image_ids()}
    assert doc["cameras_with_images"] == len(used)
    assert doc["cameras_without_images"] == rec.num_cameras() - len(used)
    assert [c["camera_id"] for c in doc["camera_models"]] == sorted(rec.cameras)
    lengths = np.array([p.track.length() for p in rec.points3D.values()])
    assert {e["length"]: e["points"] for e in doc["track_lengths"]} == dict(
        zip(*map(np.ndarray.tolist, np.unique(lengths, return_counts=True)), strict=True))
    per_image = [rec.images[i].num_points3D for i in rec.reg_image_ids()]
    assert sum(b["images"] for b in doc["observations_per_image"]) == len(per_image)
    for b in doc["observations_per_image"]:
        inside = [n for n in per_image if n >= b["min"] and (b["max"] is None or n <= b["max"])]
        assert len(inside) == b["images"]


def test_info_tables_name_model_analyzers_lines():
    out = run("info", str(HEXGP_BIN), "--table").stdout
    for line in ("cameras", "rigs", "frames", "13 (13 registered)", "points", "observations",
                 "mean track length", "mean observations per image",
                 "mean reprojection error", "stored errors", "LC classes of the images",
                 "track lengths", "observations per image"):
        assert line in out, line


def test_unused_cameras_are_counted(extra_models):
    doc = json_of("info", str(extra_models["hexgp-unused-camera"]), "--json")
    assert (doc["cameras"], doc["cameras_with_images"], doc["cameras_without_images"]) == (
        2, 1, 1)
    assert doc["camera_models"][-1] == {"camera_id": 7, "model": "PINHOLE", "width": 640,
                                        "height": 480, "params": [500.0, 500.0, 320.0, 240.0],
                                        "images": 0}
    assert "1 without images" in run("info", str(extra_models["hexgp-unused-camera"]),
                                     "--table").stdout


# ------------------------------------------------------------------------ 6-digit text models


def test_six_digit_text_model_is_current(extra_models, tmp_path):
    """A text model written with 6 significant digits is not stale: its tolerance follows its
    digits; a stored error moved by 0.1 px is still caught."""
    six = extra_models["bartoszek-6-digits"]
    stored = json_of("triangulate", str(six), "--json")["reprojection"]["colmap_stored_error"]
    assert (stored["current"], stored["points"], stored["digits"]) == (1443, 1443, 6)
    assert 0.001 < stored["max_abs_diff"] < stored["tolerance_px"] <= 0.031
    binary = json_of("triangulate", str(BARTOSZEK), "--json")["reprojection"][
        "colmap_stored_error"]
    assert (binary["current"], binary["digits"], binary["tolerance_px"]) == (1443, None, 1e-6)
    info = json_of("info", str(six), "--json")["stored_error"]
    assert {k: info[k] for k in ("current", "points", "digits")} == {
        "current": 1443, "points": 1443, "digits": 6}
    stale = tmp_path / "stale"
    shutil.copytree(six, stale)
    lines = (stale / "points3D.txt").read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    tokens = lines[k].split()
    tokens[7] = f"{float(tokens[7]) + 0.1:.6g}"
    lines[k] = " ".join(tokens)
    (stale / "points3D.txt").write_text("\n".join(lines) + "\n")
    stored = json_of("triangulate", str(stale), "--json")["reprojection"]["colmap_stored_error"]
    assert stored["current"] == 1442


# ------------------------------------------------------------------------ poses-only models


def poses_only(tmp_path: Path, source: Path, how: str) -> Path:
    d = tmp_path / how
    if how == "pycolmap":  # every point deleted: the keypoints reference none, 0 records
        rec = pycolmap.Reconstruction(str(source))
        for pid in list(rec.point3D_ids()):
            rec.delete_point3D(pid)
        d.mkdir()
        (rec.write_text if (source / "points3D.txt").is_file() else rec.write)(str(d))
        return d
    shutil.copytree(source, d)
    points = next(d.glob("points3D.*"))
    if how == "no-file":
        points.unlink()
    else:
        points.write_bytes(b"")
    return d


@pytest.mark.parametrize("source,how", [(HEXGP_BIN, "no-file"), (HEXGP_BIN, "empty-file"),
                                        (HEXGP_BIN, "pycolmap"), (HEXGP_TXT, "no-file"),
                                        (HEXGP_TXT, "empty-file"), (HEXGP_TXT, "pycolmap")])
def test_poses_only_models(tmp_path, source, how):
    model = poses_only(tmp_path, source, how)
    full = json_of("factorize", str(source), "--json")
    doc = json_of("factorize", str(model), "--json")
    assert [c["P"] for c in doc["images"]] == [c["P"] for c in full["images"]]
    info = json_of("info", str(model), "--json")
    assert (info["cameras"], info["images"], info["points"], info["observations"]) == (
        1, 13, 0, 0)
    assert info["stored_error"] is None
    if how == "pycolmap":  # pycolmap's own numbers of a model without points
        rec = pycolmap.Reconstruction(str(model))
        assert (info["mean_track_length"], info["mean_observations_per_image"],
                info["mean_reprojection_error"]) == (
            rec.compute_mean_track_length(), rec.compute_mean_observations_per_reg_image(),
            rec.compute_mean_reprojection_error()) == (0.0, 0.0, 0.0)
    res = run("triangulate", str(model))
    assert res.exit_code == 2
    assert res.stderr == (f"Error: {model}: no points to triangulate: the input has cameras "
                          "and images only (info and factorize work on it)\n")


@pytest.mark.parametrize("source", [HEXGP_BIN, HEXGP_TXT])
def test_a_points_file_of_no_points_with_references_is_refused(tmp_path, source):
    """A points3D file that holds no point while the keypoints reference points (cut to its
    header, or its points deleted by hand) is damaged, not poses-only: named, exit 2."""
    d = tmp_path / "m"
    shutil.copytree(source, d)
    binary = (d / "points3D.bin").is_file()
    (d / ("points3D.bin" if binary else "points3D.txt")).write_bytes(
        bytes(8) if binary else b"# 3D point list\n")
    res = run("info", str(d), "--json")
    assert res.exit_code == 2 and res.stdout == ""
    assert res.stderr.startswith(f"Error: {d}/images.bin: byte 8: " if binary
                                 else f"Error: {d}/images.txt:5: ")
    assert ("image 21: point2D 2 references point3D 132, but points3D."
            f"{'bin' if binary else 'txt'} holds no point") in res.stderr


# ------------------------------------------------------------------------ output mode


def test_json_off_a_terminal_tables_on_one(tmp_path):
    """Without --json or --table: JSON when stdout is not a terminal (CliRunner, a pipe),
    tables on a terminal (a pseudo-terminal); --json and --table choose anywhere."""
    for args in (["factorize", str(HOUSE)], ["triangulate", str(HOUSE)],
                 ["info", str(HOUSE)],
                 ["filter", str(BARTOSZEK), "-o", str(tmp_path / "f")]):
        assert json.loads(run(*args).stdout)["schema"].startswith("lcfact.")
        assert json.loads(run(*args, "--json", *(["--overwrite"] if "-o" in args else [])
                              ).stdout)["schema"].startswith("lcfact.")
        table = run(*args, "--table", *(["--overwrite"] if "-o" in args else [])).stdout
        assert table.lstrip().startswith(("LC factors of", "lcfact ")), args
        res = run(*args, "--json", "--table")
        assert res.exit_code == 2
        assert res.stderr == "Error: --json and --table: give one of them\n"
    shown = readme.run("lcfact info fixtures/vgg-house", ROOT)
    assert shown.lstrip().startswith("lcfact info fixtures/vgg-house")
    piped = readme.run("lcfact info fixtures/vgg-house | cat", ROOT)
    assert json.loads(piped)["schema"] == "lcfact.info/2"


def test_factorize_output_file_and_stdout(tmp_path):
    out = tmp_path / "f.json"
    res = run("factorize", str(HOUSE), "-o", str(out))
    assert res.exit_code == 0 and res.stdout == ""
    assert json.loads(out.read_text())["schema"] == "lcfact.factors/2"
    res = run("factorize", str(HOUSE), "-o", str(out), "--json")
    assert json.loads(res.stdout) == json.loads(out.read_text())
    res = run("factorize", str(HOUSE), "-o", str(out), "--table")
    assert "LC factors of" in res.stdout


def test_choices_are_case_insensitive(tmp_path):
    res = run("triangulate", str(BARTOSZEK), "-o", str(tmp_path / "m"), "--output-type", "TXT",
              "--format", "COLMAP", "--worst-by", "Angle", "--worst", "1", "--json")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "m" / "points3D.txt").is_file()
    a = json_of("factorize", str(HOUSE), "--mirror", "PLUS", "--f-sign", "Negative")
    assert a == json_of("factorize", str(HOUSE))


def test_tracks_is_the_former_points(tmp_path):
    """--tracks, the former name of --points, still works and keeps its former columns."""
    run("triangulate", str(HOUSE), "--points", str(tmp_path / "p.csv"))
    run("triangulate", str(HOUSE), "--tracks", str(tmp_path / "t.csv"))
    new, old = ((tmp_path / n).read_text().split("\n", 1) for n in ("p.csv", "t.csv"))
    assert new[1] == old[1]
    assert new[0].startswith("point,status,lines,observations,")
    assert old[0].startswith("track,status,views,observations,")
    res = run("triangulate", str(HOUSE), "--points", str(tmp_path / "a"), "--tracks",
              str(tmp_path / "b"))
    assert res.exit_code == 2
    assert res.stderr == "Error: --tracks is the former name of --points: give one of them\n"


def test_factors_reader_takes_both_versions(tmp_path):
    doc = json_of("factorize", str(DINO), "--json")
    (tmp_path / "v2.json").write_text(json.dumps(doc))
    old = {**doc, "schema": "lcfact.factors/1",
           "cameras": [{**{k: v for k, v in c.items() if k != "class"}, "type": c["class"]}
                       for c in doc.pop("images")]}
    (tmp_path / "v1.json").write_text(json.dumps(old))
    v1 = json_of("factorize", str(tmp_path / "v1.json"), "--json")
    v2 = json_of("factorize", str(tmp_path / "v2.json"), "--json")
    assert [c["P"] for c in v1["images"]] == [c["P"] for c in v2["images"]]
    assert np.allclose([c["P"] for c in v2["images"]], [c["P"] for c in doc["images"]]
                       if "images" in doc else [c["P"] for c in old["cameras"]], rtol=1e-12)


# ------------------------------------------------------------------------ the vocabulary


RETIRED_KEYS = {"tracks", "track", "views", "types", "type", "total", "no_consensus_tracks"}
"""JSON keys of the /1 schemas whose words the vocabulary retired (a point is not a track, an
image not a camera, a class not a type)."""
RETIRED_WORDS = re.compile(r"\btracks\b|(?<!multi-)\bviews?\b|cameras by class|cameras only|"
                           r"cameras/tracks", re.I)
"""Phrases the CLI's help no longer uses ("track" stays: a point's track)."""


def keys(doc: object, path: str = "$") -> list[tuple[str, str, object]]:
    """(path, key, value) of every key in a JSON document."""
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append((path, k, v))
            out += keys(v, f"{path}.{k}")
    elif isinstance(doc, list):
        for v in doc:
            out += keys(v, f"{path}[]")
    return out


def test_json_keys_use_the_vocabulary(tmp_path):
    docs = [
        json_of("factorize", str(HOUSE), "--json", "--krt", "--matrices"),
        json_of("factorize", str(DINO), "--json"),
        json_of("triangulate", str(BARTOSZEK), "--json", "--refine", "--per-image", "--worst",
                "3", "--robust", "--min-track-length", "3", "-o", str(tmp_path / "m")),
        json_of("triangulate", str(FIXTURES / "bundler-kermit"), "--json", "--worst", "2"),
        json_of("filter", str(BARTOSZEK), "-o", str(tmp_path / "f"), "--json"),
        json_of("info", str(HOUSE), "--json"),
        json_of("info", str(HEXGP_BIN), "--json"),
        json_of("info", str(FIXTURES / "bundler-kermit"), "--json"),
    ]
    for doc in docs:
        assert doc["schema"].endswith("/2")
        for path, key, value in keys(doc):
            assert key not in RETIRED_KEYS, f"{doc['schema']} {path}.{key}"
            if key == "cameras":  # the COLMAP cameras: a count
                assert isinstance(value, int), f"{doc['schema']} {path}.cameras"
    run("triangulate", str(HOUSE), "--points", str(tmp_path / "p.jsonl"))
    row = json.loads((tmp_path / "p.jsonl").read_text().splitlines()[0])
    assert not set(row) & RETIRED_KEYS


def test_help_uses_the_vocabulary():
    texts = {"lcfact": run("--help").stdout}
    for name in cli.commands:
        texts[name] = run(name, "--help").stdout
    for name, text in texts.items():
        found = RETIRED_WORDS.findall(text)
        assert not found, f"{name} --help says {found}"
    assert "--tracks" not in texts["triangulate"]  # the former spelling is hidden


# ------------------------------------------------------------------------ the README


def flag_table() -> tuple[list[str], dict[str, dict[str, str]]]:
    """The README's flag x command table: its command columns, and per command the flags
    whose cell does not start with "—"."""
    lines = README[README.index("| flag | `factorize`"):].splitlines()
    header = [c.strip().strip("`") for c in lines[0].strip("|").split("|")]
    commands = header[1:]
    table: dict[str, dict[str, str]] = {c: {} for c in commands}
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        flags = re.findall(r"`(-[-\w]+)", cells[0])
        for command, cell in zip(commands, cells[1:], strict=True):
            if not cell.startswith("—"):
                for flag in flags:
                    table[command][flag] = cell
    return commands, table


def test_every_command_and_flag_is_in_the_readme_table():
    commands, table = flag_table()
    assert sorted(commands) == sorted(cli.commands)
    for name, command in cli.commands.items():
        ctx = click.Context(command, info_name=name, help_option_names=["-h", "--help"])
        for param in command.get_params(ctx):
            if not isinstance(param, click.Option) or param.hidden:
                continue
            for opt in param.opts:
                assert opt in table[name], f"lcfact {name} {opt} is not in the README's table"
        listed = {o for p in command.get_params(ctx) if isinstance(p, click.Option)
                  and not p.hidden for o in p.opts}
        assert set(table[name]) <= listed, f"{name}: the table lists flags it does not have"


def test_vocabulary_table_is_in_the_readme():
    section = README[README.index("## Vocabulary"):README.index("## Commands")]
    for word in ("*camera*", "*image*", "*point*", "*track*", "*observation*", "*LC class*"):
        assert word in section, word


@pytest.mark.skipif(shutil.which("bash") is None, reason="the README's examples are bash")
def test_readme_transcripts_are_the_real_output():
    """Every command of the README's console blocks runs and prints its transcript exactly
    (regenerate with tests/readme/regenerate.py; where jq is not installed, its stand-in
    tests/readme/bin/jq runs the README's filters in libjq)."""
    assert len(readme.commands(README)) >= 12
    same_but_roundoff(readme.regenerate(README), README)


@pytest.mark.skipif(shutil.which("jq") is None, reason="compared with the jq command")
def test_the_jq_stand_in_prints_what_jq_prints(tmp_path, monkeypatch):
    """Each README command piping into jq prints the same through the stand-in that runs
    where jq is not installed (tests/readme/bin/jq) as through jq."""
    piped = [c for c in readme.commands(README) if "jq " in c]
    assert len(piped) >= 5
    (tmp_path / "fixtures").symlink_to(FIXTURES)
    which = shutil.which
    real = [readme.run(c, tmp_path) for c in piped]
    monkeypatch.setattr(readme.shutil, "which", lambda n: None if n == "jq" else which(n))
    stand_in = [readme.run(c, tmp_path) for c in piped]
    for a, b in zip(stand_in, real, strict=True):
        same_but_roundoff(a, b)


_RULE = re.compile(r"[ ─━]+")
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def same_but_roundoff(got: str, expected: str, rtol: float = 1e-9, floor: float = 1e-9,
                      ) -> None:
    """``got`` equals ``expected`` except in the last digits of its numbers: every other
    character is the same, and numbers agree to ``rtol`` or are both below ``floor`` in size
    (roundoff-sized quantities, e.g. a rebuild residual of 1e-16, move whole across CPUs and
    numpy's SIMD kernels: CI runs the suite on another instruction set)."""
    g_lines, e_lines = got.splitlines(), expected.splitlines()
    assert len(g_lines) == len(e_lines), "the transcripts have other lines"
    for g, e in zip(g_lines, e_lines, strict=True):
        if g == e:
            continue
        # a number of another width widens its table column: spacing and rules may move
        assert _RULE.sub(" ", _NUMBER.sub("#", g)) == _RULE.sub(" ", _NUMBER.sub("#", e)), \
            f"{g!r} != {e!r}"
        for a, b in zip(_NUMBER.findall(g), _NUMBER.findall(e), strict=True):
            x, y = float(a), float(b)
            assert (abs(x) < floor and abs(y) < floor) or abs(x - y) <= rtol * max(
                abs(x), abs(y)), f"{a} != {b} in {e!r}"


def test_roundoff_comparison_is_sharp():
    same_but_roundoff("mean 0.3721 residual 1e-16\n", "mean 0.3721 residual 2.2e-16\n")
    same_but_roundoff("│ 1e-16   │\n└─────────┘\n", "│ 2.2e-16 │\n└───────────┘\n")
    for bad in ("mean 0.3722 residual 1e-16\n", "mode 0.3721 residual 1e-16\n",
                "mean 0.3721 residual 1e-16 extra\n"):
        with pytest.raises(AssertionError):
            same_but_roundoff(bad, "mean 0.3721 residual 1e-16\n")


def test_titles_do_not_break_paths(tmp_path):
    deep = tmp_path / "a-rather-long-folder-name" / "another-long-folder-name" / "model"
    shutil.copytree(HEXGP_BIN, deep)
    out = run("info", str(deep), "--table", env={"COLUMNS": "200"}).stdout
    assert f"lcfact info {deep}" in out.splitlines()[0]
