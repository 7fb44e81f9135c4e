"""The golden files checked independently of lcfact, and against the code that writes them.

* ``house_factors.json``: every camera rebuilt from its stored parameters with the paper's
  equation (2.3), written out here factor by factor (mirror pi + xoy, docs/conventions.md
  §2.1), and the parameters compared with what numpy's SVD and scipy's RQ say about the raw P files.
* ``info_*.json``: COLMAP counts against pycolmap's own reading of the model; VGG counts by a
  plain-Python count of the raw nview-corners files, and against the fixtures' SOURCE.md.
* ``tests/golden/regenerate.py`` reproduces every golden from the CLI (so they cannot drift from
  the code), and its comparison does notice a change.

Tolerances follow from the conditioning: a backward-stable computation on a camera errs by a
few ``eps * cond`` in relative terms; ``cond(M)`` of the house cameras is about 1.3e3.
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import sys
from collections import Counter
from pathlib import Path
from types import ModuleType

import numpy as np
import pycolmap
import pytest
import scipy.linalg
from conftest import (
    BARTOSZEK,
    BARTOSZEK_PINHOLE,
    DINO,
    FIXTURES,
    HEXGP_BIN,
    HEXGP_TXT,
    HOUSE,
)

GOLDEN = Path(__file__).parent / "golden"
EPS = np.finfo(float).eps
HOUSE_DOC = json.loads((GOLDEN / "house_factors.json").read_text())
HOUSE_IDS = [c["name"] for c in HOUSE_DOC["images"]]


@pytest.fixture(scope="module")
def regenerate() -> ModuleType:
    spec = importlib.util.spec_from_file_location("golden_regenerate", GOLDEN / "regenerate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


# ------------------------------------------------------------------- house_factors.json


def paper_pinhole(params: dict[str, float], c: float) -> tuple[np.ndarray, ...]:
    """three2two (3x4), central projection (4x4), reflected centre of equation (2.3), mirror
    pi_R = pi + xoy, written from the paper's definitions (not from lcfact)."""
    f, sigma, tau, u, v, alpha = (params[k] for k in ("f", "sigma", "tau", "u", "v", "alpha"))
    r, theta = params["r"], params["theta"]
    centre = np.array([params["x_s"], params["y_s"], params["z_s"]])
    n = np.array([r * math.cos(theta), r * math.sin(theta), c])  # c = sqrt(1 - r^2) = n_z
    s = np.append(centre, 1.0)                                    # (s)
    d = f - n @ centre                                            # d = f - n.S
    pi = np.append(n, d)                                          # (pi)
    central = np.eye(4) - np.outer(s, pi) / (s @ pi)              # 1: central projection
    s_r = np.array([n[0], n[1], c + 1, 0.0])                      # (S_R)
    pi_r = np.array([n[0], n[1], c + 1, d])                       # (pi_R)
    reflection = np.eye(4) - 2 * np.outer(s_r, pi_r) / (s_r @ pi_r)  # 2
    cutting = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # 3, (2.1)
    star = reflection @ s                                         # reflected centre S*
    u_s, v_s = star[0] / star[3], star[1] / star[3]
    t4 = np.array([[1, 0, -u_s], [0, 1, -v_s], [0, 0, 1]])
    ca, sa = math.cos(alpha), math.sin(alpha)
    r5 = np.array([[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]])         # rotation by -alpha
    s6 = np.diag([sigma, 1.0, 1.0])
    h7 = np.array([[1, tau, 0], [0, 1, 0], [0, 0, 1]])
    t8 = np.array([[1, 0, u], [0, 1, v], [0, 0, 1]])
    three2two = t8 @ h7 @ s6 @ r5 @ t4 @ cutting @ reflection
    return three2two, central, star / star[3], n, d


def rq_krt(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """scipy.linalg.rq with the signs of docs/conventions.md §5: M = scale * K R, K[2,2] = 1
    with a positive diagonal, det R = +1."""
    k, r = scipy.linalg.rq(m)
    sign = np.diag(np.sign(np.diag(k)))
    k, r = k @ sign, sign @ r
    scale = k[2, 2]
    k = k / scale
    if np.linalg.det(r) < 0:
        r, scale = -r, -scale
    return k, r, float(scale)


def test_house_document_header():
    doc = HOUSE_DOC
    assert doc["schema"] == "lcfact.factors/2"
    assert doc["input"] == {"path": "fixtures/vgg-house", "format": "vgg"}
    assert doc["conventions"]["mirror"] == "plus"  # the checks below are written for it
    assert doc["conventions"]["f_sign"] == "negative"
    files = sorted((HOUSE / "3D").glob("house.*.P"))
    assert [p.name[:-2] for p in files] == HOUSE_IDS
    assert [c["index"] for c in doc["images"]] == list(range(len(files)))
    assert doc["summary"]["images"] == len(files) == 10
    assert doc["summary"]["classes"] == {"pinhole": 10, "affine": 0, "general": 0, "invalid": 0,
                                       "refused": 0}
    assert doc["summary"]["max_residual"] == max(c["residual"] for c in doc["images"])
    assert doc["summary"]["warnings"] == 0


@pytest.mark.parametrize("index", range(len(HOUSE_IDS)), ids=HOUSE_IDS)
def test_house_camera_independently(index):
    cam = HOUSE_DOC["images"][index]
    params, derived = cam["params"], cam["derived"]
    assert cam["class"] == "pinhole" and cam["status"] == "ok" and not cam["warnings"]
    # the stored P is the fixture's P file, digit for digit (shortest round-trip floats)
    p = np.loadtxt(HOUSE / "3D" / f"{cam['name']}.P")
    np.testing.assert_array_equal(np.array(cam["P"]), p)
    m, m3 = p[:, :3], p[2, :3]
    cond_m = np.linalg.cond(m)
    tol = 10 * EPS * cond_m  # relative, for quantities a stable algorithm gets from M
    f = params["f"]
    centre = np.array([params["x_s"], params["y_s"], params["z_s"]])
    # the scale of u_s, v_s (docs/conventions.md §1)
    size = max(1.0, float(np.linalg.norm(centre)), abs(f))

    # (2.3): P = scale * three2two @ C, rebuilt from the 11 parameters and c
    three2two, central, star, n, d = paper_pinhole(params, derived["c"])
    rebuilt = cam["scale"] * three2two @ central
    assert np.linalg.norm(rebuilt - p) / np.linalg.norm(p) <= 1e-12
    assert cam["residual"] <= 1e-12
    # derived values: d = f - n.S; (u_s, v_s) is the reflected centre, which lies at z = -f
    # (docs/conventions.md §1, the (2.3) row); the paper's closed form of u_s, v_s agrees
    assert derived["d"] == pytest.approx(d, rel=tol, abs=tol * size)
    assert abs(star[2] + f) <= tol * size
    k = params["r"] * (f + centre[2]) / (1 + derived["c"])
    for key, got, paper in (("u_s", star[0], centre[0] - k * math.cos(params["theta"])),
                            ("v_s", star[1], centre[1] - k * math.sin(params["theta"]))):
        assert abs(derived[key] - got) <= tol * size, key
        assert abs(derived[key] - paper) <= tol * size, key

    # (2.4), docs/conventions.md §2.1: n is the third row of M, normalized with n_z >= 0
    s = np.sign(m3[2])
    np.testing.assert_allclose(n, s * m3 / np.linalg.norm(m3), rtol=0, atol=1e-14)
    assert derived["c"] >= 0
    assert derived["c"] == pytest.approx(math.sqrt(1 - params["r"] ** 2), abs=1e-14 / derived[
        "c"])
    # the scale of (2.3) is -s ||m3|| f (docs/conventions.md §2.1)
    assert cam["scale"] == pytest.approx(-s * np.linalg.norm(m3) * f, rel=tol)

    # the centre is the right null vector of P (numpy SVD). A null vector's direction errs by
    # ~eps / (sigma3/sigma1 of P); dehomogenising multiplies that by about 1 + |S|^2.
    _, sv, vt = np.linalg.svd(p)
    null = vt[3, :3] / vt[3, 3]
    assert np.abs(null - centre).max() <= 10 * EPS * sv[0] / sv[2] * (
        1 + float(centre @ centre))

    # f, sigma, tau, u, v, alpha against scipy's RQ of M_n = s M / ||m3|| (docs/conventions.md §5):
    # M_n = lambda K R with K = [[|f sigma|, |f| tau, u], [0, |f|, v], [0, 0, 1]] and
    # R = (-sign sigma) diag(sign(f sigma), sign f, 1) diag(R_alpha, 1) Q (mirror plus)
    mn = s * m / np.linalg.norm(m3)
    kk, rr, lam = rq_krt(mn)
    scale_k = np.abs(kk).max()
    assert f < 0  # f_sign "negative"
    assert abs(kk[1, 1] - abs(f)) <= tol * scale_k
    assert abs(kk[0, 0] - abs(f * params["sigma"])) <= tol * scale_k
    assert abs(kk[0, 1] - abs(f) * params["tau"]) <= tol * scale_k
    assert abs(kk[0, 2] - params["u"]) <= tol * scale_k
    assert abs(kk[1, 2] - params["v"]) <= tol * scale_k
    det_mn = np.linalg.det(mn)
    # sigma = det(M_n) / f^2 (docs/conventions.md §2.3)
    assert np.sign(params["sigma"]) == np.sign(det_mn)
    assert params["sigma"] == pytest.approx(det_mn / f**2, rel=tol)
    assert lam == pytest.approx(np.sign(det_mn), rel=tol)
    e3 = np.array([0.0, 0, 1])
    q = np.eye(3) - np.outer(n + e3, n + e3) / (1 + derived["c"])
    sig = np.sign(params["sigma"])
    r_alpha = -sig * np.diag([np.sign(f) * sig, np.sign(f), 1.0]) @ rr @ q
    ca, sa = math.cos(params["alpha"]), math.sin(params["alpha"])
    np.testing.assert_allclose(r_alpha, [[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]], rtol=0,
                               atol=tol)

    # image_plane_in_front: the plane lies on the side the camera faces iff f sign(det M_n) < 0
    # (docs/conventions.md §2.2; det M_n > 0 means n points forward). The house reconstruction
    # is mirrored: every house point is behind every camera in that oriented sense
    # (n.(Y - S) sign(det M_n) < 0), so "in front" is the camera's forward side, not the side
    # the points are on.
    assert cam["image_plane_in_front"] is bool(f * np.sign(det_mn) < 0)
    points = np.loadtxt(HOUSE / "3D" / "house.p3d")
    assert ((points - centre) @ n * np.sign(det_mn) < 0).all()

    # --krt: P = scale K [R | t] with det R = +1, K and R those of scipy's RQ of P itself
    krt = cam["krt"]
    kk, rr, lam = rq_krt(m)
    k_lc, r_lc, t_lc = (np.array(krt[key]) for key in ("K", "R", "t"))
    assert np.abs(k_lc - kk).max() <= tol * np.abs(kk).max()
    assert np.abs(r_lc - rr).max() <= tol
    assert krt["scale"] == pytest.approx(lam, rel=tol)
    np.testing.assert_allclose(krt["centre"], centre, rtol=0, atol=tol * size)
    np.testing.assert_allclose(t_lc, -r_lc @ centre, rtol=0, atol=tol * size)
    rebuilt = krt["scale"] * k_lc @ np.hstack([r_lc, t_lc[:, None]])
    assert np.linalg.norm(rebuilt - p) / np.linalg.norm(p) <= 1e-12
    assert max(krt["rq_difference"].values()) <= 1e-12

    # conditioning: documented as estimates within a factor of 3 of the SVD's values
    sm = np.linalg.svd(m, compute_uv=False)
    exact = {"p": sv[2] / sv[0], "m": sm[2] / sm[0], "m3": np.linalg.norm(m3) / np.linalg.norm(m)}
    for key, value in exact.items():
        assert value / 3 <= cam["conditioning"][key] <= 3 * value, key


# ------------------------------------------------------------------- info_*.json


def info_golden(case: str) -> dict:
    return json.loads((GOLDEN / f"info_{case.replace('/', '_')}.json").read_text())


def histogram(lengths) -> list[dict[str, int]]:
    return [{"length": k, "points": v} for k, v in sorted(Counter(lengths).items())]


COLMAP_CASES = {"colmap-bartoszek": BARTOSZEK, "colmap-bartoszek/dense/0": BARTOSZEK_PINHOLE,
                "colmap-hexgp/colmap_sparse": HEXGP_BIN, "colmap-hexgp/colmap_text": HEXGP_TXT}


def source_counts(case: str) -> tuple[int, int, int]:
    """(images, points3D, observations) as the fixture's SOURCE.md states them."""
    text = (FIXTURES / case.split("/")[0] / "SOURCE.md").read_text()
    found = re.search(r"images (\d+) \(all registered[^)]*\); points3D (\d+); "
                      r"observations (\d+)", text)
    assert found, "SOURCE.md no longer states the counts"
    images, points, obs = map(int, found.groups())
    return images, points, obs


@pytest.mark.parametrize("case", COLMAP_CASES)
def test_info_colmap_against_pycolmap(case):
    doc = info_golden(case)
    model = COLMAP_CASES[case]
    rec = pycolmap.Reconstruction(str(model))
    assert doc["schema"] == "lcfact.info/2"
    assert doc["input"] == {"path": f"fixtures/{case}", "format": "colmap"}
    reg = sorted(rec.reg_image_ids())
    assert doc["images"] == len(reg) == rec.num_reg_images()
    # every registered image is a pinhole camera: K [R | t] with an invertible left block
    for iid in reg:
        im = rec.images[iid]
        left = (im.camera.calibration_matrix() @ im.cam_from_world().matrix())[:, :3]
        assert abs(np.linalg.det(left)) > 1e-9 * np.linalg.norm(left) ** 3
    assert doc["classes"] == {"pinhole": len(reg), "affine": 0, "general": 0, "invalid": 0}
    assert doc["cameras"] == rec.num_cameras()
    assert doc["points"] == rec.num_points3D()
    assert doc["observations"] == rec.compute_num_observations()
    assert doc["point_coordinates"] is True
    lengths = [p.track.length() for p in rec.points3D.values()]
    assert doc["track_lengths"] == histogram(lengths)
    assert doc["mean_track_length"] == pytest.approx(rec.compute_mean_track_length(),
                                                     rel=1e-15)
    used = Counter(rec.images[i].camera_id for i in reg)
    expected = [{"camera_id": cid, "model": rec.cameras[cid].model.name,
                 "width": rec.cameras[cid].width, "height": rec.cameras[cid].height,
                 "params": rec.cameras[cid].params.tolist(), "images": used[cid]}
                for cid in sorted(used)]
    assert doc["camera_models"] == expected
    files = sorted(p.name for p in model.iterdir() if p.stem in ("rigs", "frames"))
    assert doc["rig_frame_files"] == files
    assert (doc["images"], doc["points"], doc["observations"]) == source_counts(case)


def hand_count(nview: Path, p_files: list[Path]) -> dict:
    """What an nview-corners file and its P files hold, counted with plain Python."""
    rows = [line.split() for line in nview.read_text().splitlines() if line.strip()]
    views = len(p_files)
    assert all(len(row) == views for row in rows)
    present = [[tok not in ("*", "-1") for tok in row] for row in rows]
    kinds = Counter()
    for path in p_files:
        p = [[float(x) for x in line.split()] for line in path.read_text().splitlines()
             if line.strip()]
        if p[2][:3] == [0.0, 0.0, 0.0] and p[2][3] != 0:
            kinds["affine"] += 1
        elif abs(np.linalg.det(np.array(p)[:, :3])) > 0:
            kinds["pinhole"] += 1
        else:
            kinds["other"] += 1
    return {"views": views, "tracks": len(rows), "lengths": [sum(r) for r in present],
            "per_view": [sum(r[v] for r in present) for v in range(views)], "kinds": kinds}


VGG_CASES = {"vgg-house": (HOUSE / "2D" / "house.nview-corners", HOUSE / "3D", "house"),
             "vgg-rotdino-affine": (DINO / "rotdino.nview-corners", DINO, "rotdino")}


@pytest.mark.parametrize("case", VGG_CASES)
def test_info_vgg_by_hand(case):
    nview, pdir, stem = VGG_CASES[case]
    p_files = sorted(pdir.glob(f"{stem}.*.P"))
    count = hand_count(nview, p_files)
    doc = info_golden(case)
    assert doc["schema"] == "lcfact.info/2"
    assert doc["input"] == {"path": f"fixtures/{case}", "format": "vgg"}
    kind = "pinhole" if case == "vgg-house" else "affine"
    assert count["kinds"] == {kind: count["views"]}
    assert doc["classes"] == {"pinhole": 0, "affine": 0, "general": 0, "invalid": 0,
                              kind: count["views"]}
    assert doc["images"] == doc["cameras"] == count["views"]
    assert doc["points"] == count["tracks"]
    assert doc["observations"] == sum(count["lengths"])
    assert doc["track_lengths"] == histogram(count["lengths"])
    assert doc["mean_track_length"] == sum(count["lengths"]) / count["tracks"]
    p3d = pdir / f"{stem}.p3d"
    assert doc["point_coordinates"] is True
    assert len([line for line in p3d.read_text().splitlines() if line.strip()]) == count[
        "tracks"]
    assert doc["camera_models"] == [] and doc["rig_frame_files"] == []


def test_dino_hand_count_matches_source_md():
    """The fixture's SOURCE.md, "Counts": views, tracks, observations, track lengths and
    per-view observations, against the hand count of the files."""
    text = (DINO / "SOURCE.md").read_text()
    found = re.search(r"views (\d+); tracks \(3D points\) (\d+); observations (\d+) image "
                      r"points.*?track lengths [^(]*\(([^)]*)\); per-view observations "
                      r"(\d+) \S+ (\d+)", text)
    assert found, "SOURCE.md no longer states the counts"
    views, tracks, obs, lengths, lo, hi = found.groups()
    nview, pdir, stem = VGG_CASES["vgg-rotdino-affine"]
    count = hand_count(nview, sorted(pdir.glob(f"{stem}.*.P")))
    assert (count["views"], count["tracks"], sum(count["lengths"])) == (int(views),
                                                                          int(tracks), int(obs))
    stated = dict(tuple(map(int, e.split(":"))) for e in lengths.split(","))
    assert dict(Counter(count["lengths"])) == stated
    assert (min(count["per_view"]), max(count["per_view"])) == (int(lo), int(hi))


# ------------------------------------------------------------------- regenerate.py


def test_goldens_are_what_the_code_writes(regenerate, capsys):
    """`regenerate.py --check`: the info goldens byte for byte, the factorization golden to
    1e-9 relative (its last digits depend on the CPU, see regenerate.py). Perturbing every
    house P entry by a few ulp moves no stored number by more than 5e-12 relative (tau, the
    smallest parameter, ~2e-4) apart from the round-off measures, which are bounded instead:
    1e-9 leaves a margin of 200 and still catches any real change of the code's numbers."""
    assert regenerate.main(["--check", "--rtol", "1e-9"]) == 0, capsys.readouterr().out
    names = {g.name for g in regenerate.GOLDENS}
    assert names == {p.name for p in GOLDEN.glob("*.json")}  # every golden is regenerated


def test_regenerate_rewrites_and_check_notices(regenerate, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(regenerate, "GOLDEN", tmp_path)
    assert regenerate.main([]) == 0
    for g in regenerate.GOLDENS:
        committed, written = (GOLDEN / g.name).read_bytes(), (tmp_path / g.name).read_bytes()
        assert regenerate.differences(g, committed, written, None if g.exact else 1e-9) == []
    bad = tmp_path / "info_vgg-house.json"
    bad.write_text(bad.read_text().replace('"observations": 2846', '"observations": 2847'))
    capsys.readouterr()
    assert regenerate.main(["--check", "--rtol", "1e-9"]) == 1
    out = capsys.readouterr().out
    assert "info_vgg-house.json: differs" in out and '+  "observations": 2846,' in out
    assert regenerate.main([]) == 0  # rewrites it
    assert regenerate.main(["--check", "--rtol", "1e-9"]) == 0


def replace_number(raw: bytes, old: float, new: float) -> bytes:
    """The golden's text with one number rewritten in place (everything else byte-identical)."""
    assert raw.count(repr(old).encode()) == 1 and repr(new) != repr(old)
    return raw.replace(repr(old).encode(), repr(new).encode())


def test_comparison_is_strict_where_it_should_be(regenerate):
    """The check itself can fail: a change beyond the tolerance, any change in an exact golden,
    a round-off measure above its bound, a changed string."""
    house = next(g for g in regenerate.GOLDENS if g.name == "house_factors.json")
    raw = (GOLDEN / house.name).read_bytes()
    cam = json.loads(raw)["images"][3]
    f, residual = cam["params"]["f"], cam["residual"]
    assert regenerate.differences(house, raw, raw, None) == []
    bigger = replace_number(raw, f, f * (1 + 1e-6))
    assert regenerate.differences(house, raw, bigger, 1e-9) == [
        f"$.images[3].params.f: {f!r} != {f * (1 + 1e-6)!r}"]
    assert regenerate.differences(house, raw, bigger, None)[0] == "not byte-identical:"
    last_digits = replace_number(raw, f, f * (1 + 1e-13))
    assert regenerate.differences(house, raw, last_digits, 1e-9) == []  # another CPU
    assert regenerate.differences(house, raw, last_digits, None) != []  # bytes by default
    assert regenerate.differences(house, raw, replace_number(raw, residual, 4e-16), 1e-9) == []
    assert regenerate.differences(house, raw, replace_number(raw, residual, 1e-6), 1e-9) == [
        f"$.images[3].residual: round-off {residual!r} / 1e-06 above 1e-12"]
    renamed = raw.replace(b'"house.003"', b'"house.103"')
    assert regenerate.differences(house, raw, renamed, 1e-9) == [
        "$.images[3].name: 'house.003' != 'house.103'"]

    info = next(g for g in regenerate.GOLDENS if g.name == "info_vgg-house.json")
    assert info.exact
    raw = (GOLDEN / info.name).read_bytes()
    mean = json.loads(raw)["mean_track_length"]
    nudged = replace_number(raw, mean, float(np.nextafter(mean, 1e9)))
    assert regenerate.differences(info, raw, nudged, 1e-9) != []  # exact: --rtol ignored
