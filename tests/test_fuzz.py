"""Property-based fuzzing of every reader: mutated valid inputs either parse or fail cleanly.

The only allowed outcomes are a scene (which then factorizes and triangulates without an
exception) or an :class:`~lcfact.errors.InputError` that names the file and, except for a few
whole-file conditions, a line or byte position.

Fast profile (the normal test run): ``LCFACT_FUZZ_EXAMPLES`` examples per reader (default
60). Long profile: ``.venv/bin/python -m pytest -m slow tests/test_fuzz.py`` runs 10 000
examples per reader.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import HOUSE, ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lcfact.errors import InputError
from lcfact.io import read_scene
from lcfact.io.camlist import parse as parse_camlist
from lcfact.io.factors_json import parse as parse_factors
from lcfact.io.jsonio import dumps
from lcfact.kernels.factorize import factorize
from lcfact.kernels.triangulate import triangulate
from lcfact.reports.factors import factors_document

sys.path.insert(0, str(ROOT / "tests" / "benchmarks"))
from synth import write_model  # noqa: E402

from lcfact.io.colmap.parse import read_model  # noqa: E402
from lcfact.io.colmap.write import write_colmap  # noqa: E402
from lcfact.kernels import dispatch  # noqa: E402

FAST = int(os.environ.get("LCFACT_FUZZ_EXAMPLES", "60"))
LONG = 10_000
WHOLE_FILE = ("no camera found", "no COLMAP model", "points, but", "keypoints reference",
              "is a directory", "no such file", "expected a JSON document", "expected a list",
              "conventions.mirror", "has non-finite entries", "an observation has",
              "no VGG camera files", "unrecognised format", "several VGG data sets",
              "empty file")

TOKENS = st.sampled_from(["nan", "inf", "-1", "0", "1e309", "-1e309", "*", "x", "#", "",
                          "99999999999999999999", "1e-320", "3.5", "{", "}", "\"", ","])


@st.composite
def mutated(draw, text: str) -> str:
    """``text`` with a few token- or byte-level mutations."""
    lines = text.split("\n")
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["drop", "dup", "swap", "replace", "line_drop", "line_dup",
                                   "truncate", "insert"]))
        i = draw(st.integers(0, max(0, len(lines) - 1)))
        toks = lines[i].split(" ")
        if op == "drop" and toks:
            del toks[draw(st.integers(0, len(toks) - 1))]
        elif op == "dup" and toks:
            k = draw(st.integers(0, len(toks) - 1))
            toks.insert(k, toks[k])
        elif op == "swap" and len(toks) > 1:
            a, b = draw(st.integers(0, len(toks) - 1)), draw(st.integers(0, len(toks) - 1))
            toks[a], toks[b] = toks[b], toks[a]
        elif op == "replace" and toks:
            toks[draw(st.integers(0, len(toks) - 1))] = draw(TOKENS | st.text(max_size=4))
        elif op == "line_drop" and len(lines) > 1:
            del lines[i]
            continue
        elif op == "line_dup":
            lines.insert(i, lines[i])
            continue
        elif op == "truncate":
            lines = lines[:i] + [lines[i][: draw(st.integers(0, len(lines[i])))]]
            continue
        elif op == "insert":
            toks.insert(draw(st.integers(0, len(toks))), draw(TOKENS))
        lines[i] = " ".join(toks)
    return "\n".join(lines)


def check(call) -> None:
    """Run a reader; a scene must then factorize (and triangulate, if it has tracks)."""
    try:
        scene = call()
    except InputError as exc:
        positioned = exc.line is not None or exc.record is not None
        assert positioned or any(w in exc.message for w in WHOLE_FILE), str(exc)
        return
    fact = factorize(scene.cameras)
    if scene.num_observations:
        triangulate(scene, fact)


def base_camlist() -> str:
    rng = np.random.default_rng(1)
    cams = rng.normal(size=(3, 3, 4)) * 100
    return "".join(f"# cam{i}\n" + "".join(" ".join(repr(float(v)) for v in row) + "\n"
                                          for row in c) + "\n" for i, c in enumerate(cams))


def base_json() -> str:
    scene = read_scene(str(HOUSE / "3D" / "house.000.P"))
    return dumps(factors_document(scene, factorize(scene.cameras)))


def small_vgg(root: Path) -> None:
    for sub in ("2D", "3D"):
        (root / sub).mkdir(parents=True)
    for i in range(3):
        shutil.copy(HOUSE / "3D" / f"house.{i:03d}.P", root / "3D")
        lines = (HOUSE / "2D" / f"house.{i:03d}.corners").read_text().splitlines()[:60]
        (root / "2D" / f"house.{i:03d}.corners").write_text("\n".join(lines) + "\n")
    rows = [" ".join(str(k) if k < 60 else "*" for k in (i, i + 1, i + 2)) for i in range(0, 50, 5)]
    (root / "2D" / "house.nview-corners").write_text("\n".join(rows) + "\n")
    (root / "3D" / "house.p3d").write_text("\n".join("0.1 0.2 -5" for _ in rows) + "\n")


def small_colmap(root: Path, binary: bool) -> None:
    write_model(root, 300)
    if not binary:  # the same model as text
        m = read_model(root)
        for f in root.iterdir():
            f.unlink()
        write_colmap(m, m.point_xyz, m.point_error, root, binary=False)


# ------------------------------------------------------------------------------ tests

CAMLIST = base_camlist()
JSON = base_json()


def _camlist(text: str) -> None:
    check(lambda: parse_camlist("c.txt", text))


def _json(text: str) -> None:
    check(lambda: parse_factors("f.json", text))


def _files(make, files: list[str], data) -> None:
    """Mutate one file of a small data set in a fresh temp folder and read the folder."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "d"
        make(root)
        name = data.draw(st.sampled_from(files))
        path = root / name
        path.write_text(data.draw(mutated(path.read_text())))
        check(lambda: read_scene(str(root)))


def _binary(data) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "m"
        small_colmap(root, binary=True)
        path = root / data.draw(st.sampled_from(["cameras.bin", "images.bin", "points3D.bin"]))
        raw = bytearray(path.read_bytes())
        for _ in range(data.draw(st.integers(1, 3))):
            op = data.draw(st.sampled_from(["flip", "truncate", "insert", "delete"]))
            k = data.draw(st.integers(0, len(raw) - 1))
            if op == "flip":
                raw[k] = data.draw(st.integers(0, 255))
            elif op == "truncate":
                del raw[k:]
            elif op == "insert":
                raw[k:k] = data.draw(st.binary(min_size=1, max_size=9))
            elif op == "delete":
                del raw[k:k + data.draw(st.integers(1, 9))]
            if not raw:
                break
        path.write_bytes(bytes(raw))
        compiled = data.draw(st.booleans()) and dispatch.AVAILABLE  # the reader's two paths
        saved = dispatch.use_compiled
        dispatch.use_compiled = lambda work, n, jit=None: compiled if jit is None else jit
        try:
            check(lambda: read_scene(str(root)))
        finally:
            dispatch.use_compiled = saved


VGG_FILES = ["2D/house.nview-corners", "2D/house.000.corners", "3D/house.001.P",
             "3D/house.p3d"]
COLMAP_FILES = ["cameras.txt", "images.txt", "points3D.txt"]
SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]


def _profile(n: int):
    # the fast profile is derandomized (reproducible CI); the long one explores
    return settings(max_examples=n, deadline=None, suppress_health_check=SLOW_OK,
                    derandomize=n == FAST)


@_profile(FAST)
@given(mutated(CAMLIST))
def test_fuzz_camlist(text):
    _camlist(text)


@_profile(FAST)
@given(mutated(JSON))
def test_fuzz_factors_json(text):
    _json(text)


@_profile(FAST)
@given(st.data())
def test_fuzz_vgg(data):
    _files(small_vgg, VGG_FILES, data)


@_profile(FAST)
@given(st.data())
def test_fuzz_colmap_text(data):
    _files(lambda r: small_colmap(r, binary=False), COLMAP_FILES, data)


@_profile(FAST)
@given(st.data())
def test_fuzz_colmap_binary(data):
    _binary(data)


@_profile(FAST)
@given(st.binary(max_size=200))
def test_fuzz_random_bytes_as_camlist(raw):
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "x.txt"
        f.write_bytes(raw)
        check(lambda: read_scene(str(f)))


# ---- the long profile: python -m pytest -m slow tests/test_fuzz.py


@pytest.mark.slow
@_profile(LONG)
@given(mutated(CAMLIST))
def test_fuzz_long_camlist(text):
    _camlist(text)


@pytest.mark.slow
@_profile(LONG)
@given(mutated(JSON))
def test_fuzz_long_factors_json(text):
    _json(text)


@pytest.mark.slow
@_profile(LONG)
@given(st.data())
def test_fuzz_long_vgg(data):
    _files(small_vgg, VGG_FILES, data)


@pytest.mark.slow
@_profile(LONG)
@given(st.data())
def test_fuzz_long_colmap_text(data):
    _files(lambda r: small_colmap(r, binary=False), COLMAP_FILES, data)


@pytest.mark.slow
@_profile(LONG)
@given(st.data())
def test_fuzz_long_colmap_binary(data):
    _binary(data)
