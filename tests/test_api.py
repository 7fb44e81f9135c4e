"""The public Python API, through the names ``lcfact`` exports only (``lcfact.__all__``)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import (
    COLMAP_MODELS,
    DINO,
    HOUSE,
    ROOT,
    affine_cameras,
    general_cameras,
    pinhole_cameras,
)

import lcfact
from lcfact.cli import cli
from lcfact.io.jsonio import dumps  # the CLI's serialization, to compare with it

FIXTURE_MODELS = [HOUSE, DINO, *COLMAP_MODELS]
TOL = 1e-12


def rel_err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per camera, max |a - b| relative to b's largest entry; a, b (N, 3, 4)."""
    return np.abs(a - b).max(axis=(-2, -1)) / np.abs(b).max(axis=(-2, -1))


def mixed(rng: np.random.Generator) -> np.ndarray:
    """3 pinhole, 2 affine, 2 general, 1 zero (invalid) camera: (8, 3, 4)."""
    p, *_ = pinhole_cameras(rng, 3)
    return np.concatenate([p[:1], affine_cameras(rng, 2), p[1:2], general_cameras(rng, 2),
                           np.zeros((1, 3, 4)), p[2:]])


def refused_camera() -> np.ndarray:
    """A pinhole camera with its image plane parallel to xoy (r = 0), d != 0: the minus
    mirror is undefined for it."""
    k = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    return k @ np.hstack([np.eye(3), [[0.5], [0.2], [4.0]]])


# ------------------------------------------------------------------------ the package


def test_import_is_light():
    code = ("import sys, lcfact; print(sorted(m for m in ('pycolmap', 'rich', 'click', "
            "'matplotlib', 'numba') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout
    assert out.strip() == "[]"


def test_everything_exported_is_documented_and_typed():
    for name in lcfact.__all__:
        obj = getattr(lcfact, name)
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        assert inspect.getdoc(obj), name
        # the functions and the API's own class member by member; the classes of the
        # layers below (Scene, Triangulation, ...) document their attributes in theirs
        members = [obj] if inspect.isfunction(obj) else [
            m for k, m in vars(obj).items() if not k.startswith("_") and
            (inspect.isfunction(m) or isinstance(m, (property, classmethod)))
        ] if obj is lcfact.Factors else []
        for m in members:
            f = m.fget if isinstance(m, property) else getattr(m, "__func__", m)
            assert inspect.getdoc(f), (name, f.__name__)
            sig = inspect.signature(f)
            assert sig.return_annotation is not inspect.Signature.empty, (name, f.__name__)
            for p in sig.parameters.values():
                assert p.name in ("self", "cls") or p.annotation is not inspect.Parameter.empty, \
                    (name, f.__name__, p.name)
    for name in ("factorize", "read", "triangulate", "report"):
        doc = inspect.getdoc(getattr(lcfact, name))
        assert "Parameters\n----------" in doc and "Returns\n-------" in doc, name
    assert "shape (3, 4) or (N, 3, 4)" in inspect.getdoc(lcfact.factorize)


def test_exported_constants_have_docstrings():
    """Module-level constants carry a docstring (the string after the assignment)."""
    constants = {n for n in lcfact.__all__ if not callable(getattr(lcfact, n))} - {
        "__version__"}
    documented = set()
    for module in ("api", "geometry/factorize"):
        body = ast.parse((ROOT / "lcfact" / f"{module}.py").read_text()).body
        for a, b in zip(body, body[1:], strict=False):
            target = a.targets[0] if isinstance(a, ast.Assign) else getattr(a, "target", None)
            if (isinstance(target, ast.Name) and isinstance(b, ast.Expr)
                    and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)):
                documented.add(target.id)
    assert constants and constants <= documented


def test_parameter_names():
    assert lcfact.PARAMETERS[:11] == lcfact.PARAM_NAMES["pinhole"]
    assert set(lcfact.PARAMETERS) == {n for k in ("pinhole", "affine", "general")
                                      for n in lcfact.PARAM_NAMES[k]}
    assert lcfact.DERIVED == ("c", "d", "u_s", "v_s")
    assert lcfact.KINDS == ("pinhole", "affine", "general", "invalid")


# ------------------------------------------------------------------------------ shapes


@pytest.mark.parametrize("shape", [(0, 3, 4), (1, 3, 4), (7, 3, 4), (2, 5, 3, 4)])
def test_stack_in_stack_out(rng, shape):
    n = int(np.prod(shape[:-2]))
    p, *_ = pinhole_cameras(rng, max(n, 1))
    f = lcfact.factorize(p[:n].reshape(shape))
    assert not f.single and len(f) == n
    assert f.kind.shape == f.scale.shape == f.residual.shape == f.ok.shape == f.perm.shape \
        == (n,)
    assert all(v.shape == (n,) for v in f.params.values())
    assert all(v.shape == (n,) for v in f.derived.values())
    assert len(f.error) == n
    assert f.as_matrix().shape == (n, 3, 4)
    k = f.krt()
    assert (k.K.shape, k.R.shape, k.t.shape, k.centre.shape, k.scale.shape) == (
        (n, 3, 3), (n, 3, 3), (n, 3), (n, 3), (n,))
    c = f.compose()
    assert (c.camera.shape, c.three2two.shape, c.two2three.shape, c.normal.shape,
            c.centre.shape) == ((n, 3, 4), (n, 3, 4), (n, 4, 3), (n, 3), (n, 3))
    assert bool(f)  # even when empty, as for Rotation
    if n:
        assert np.all(rel_err(f.as_matrix(), p[:n]) <= TOL)


def test_single_in_single_out(rng):
    p, *_ = pinhole_cameras(rng, 1)
    f = lcfact.factorize(p[0])
    assert f.single
    assert isinstance(f.kind, str) and f.kind == "pinhole"
    assert isinstance(f.scale, float) and isinstance(f.residual, float)
    assert f.ok is True and f.error is None and f.perm == -1
    assert set(f.params) == set(lcfact.PARAMETERS)
    assert all(isinstance(v, float) for v in f.params.values())
    assert np.isnan(f.params["rho"]) and f.params["f"] < 0
    assert f.as_matrix().shape == (3, 4)
    assert rel_err(f.as_matrix(), p[0]) <= TOL
    k = f.krt()
    assert (k.K.shape, k.R.shape, k.t.shape, k.centre.shape, np.shape(k.scale)) == (
        (3, 3), (3, 3), (3,), (3,), ())
    c = f.compose()
    assert (c.three2two.shape, c.two2three.shape, c.normal.shape) == ((3, 4), (4, 3), (3,))
    with pytest.raises(TypeError, match="Single Factors has no len"):
        len(f)
    with pytest.raises(TypeError, match="Single Factors is not subscriptable"):
        f[0]
    with pytest.raises(TypeError, match="Single Factors is not iterable"):
        list(f)
    assert bool(f)
    assert "pinhole" in repr(f)


@pytest.mark.parametrize("shape", [(4, 4), (3,), (12,), (3, 3), (5, 3, 3), (2, 4, 3)])
def test_bad_shape_message(shape):
    with pytest.raises(ValueError) as exc:
        lcfact.factorize(np.zeros(shape))
    assert str(exc.value) == (
        f"Expected `P` to have shape (3, 4) or (N, 3, 4), got {shape}")


def test_not_numbers():
    with pytest.raises(ValueError, match="Expected `P` to be an array of numbers"):
        lcfact.factorize([["a"] * 4] * 3)


def test_options_are_checked():
    with pytest.raises(ValueError, match="'sideways' is not a valid Mirror"):
        lcfact.factorize(np.eye(3, 4), mirror="sideways")
    with pytest.raises(ValueError, match="is not a valid FSign"):
        lcfact.factorize(np.eye(3, 4), f_sign="up")


# ---------------------------------------------------------------------------- indexing


def test_indexing_like_an_array(rng):
    p = mixed(rng)
    f = lcfact.factorize(p)
    assert len(f) == 8
    # an integer gives a single camera, equal to factorizing that camera alone
    for i in (0, 1, 4, 6, -1):
        one, alone = f[i], lcfact.factorize(p[i])
        assert one.single and one.kind == alone.kind
        assert one.ok == alone.ok and one.error == alone.error
        np.testing.assert_array_equal(one.as_matrix(), f.as_matrix()[i])
        np.testing.assert_allclose(one.as_matrix(), alone.as_matrix(), rtol=0,
                                   atol=TOL * np.abs(p[i]).max() + 1e-300, equal_nan=True)
    # slices, masks and integer arrays give stacks
    assert list(f[1:4].kind) == list(f.kind[1:4])
    assert list(f[::-1].kind) == list(f.kind[::-1])
    mask = f.kind == "affine"
    sub = f[mask]
    assert not sub.single and len(sub) == 2 and set(sub.kind) == {"affine"}
    np.testing.assert_array_equal(sub.as_matrix(), f.as_matrix()[mask])
    np.testing.assert_array_equal(sub.scale, f.scale[mask])
    picked = f[[5, 0]]
    assert list(picked.kind) == [f.kind[5], f.kind[0]]
    assert picked.error == (f.error[5], f.error[0])
    np.testing.assert_array_equal(picked.perm, f.perm[[5, 0]])
    assert len(f[np.array([], dtype=int)]) == 0
    assert len(f[f.kind == "nothing"]) == 0
    # iteration yields single cameras in order
    assert [g.kind for g in f] == list(f.kind)


def test_index_errors(rng):
    f = lcfact.factorize(mixed(rng))
    with pytest.raises(IndexError):
        f[8]
    with pytest.raises(IndexError):
        f[np.ones(3, dtype=bool)]
    with pytest.raises(IndexError):
        f["pinhole"]
    with pytest.raises(IndexError, match="Expected a 1-D index"):
        f[None]


def test_frozen_and_copies(rng):
    p, *_ = pinhole_cameras(rng, 3)
    f = lcfact.factorize(p)
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.single = True  # type: ignore[misc]
    before = f.as_matrix()
    f.params["f"][:] = 1.0
    f.scale[:] = 0.0
    f.kind[:] = "affine"
    np.testing.assert_array_equal(f.as_matrix(), before)
    assert set(f.kind) == {"pinhole"}


# --------------------------------------------------------------------------- numbers


@pytest.mark.parametrize("path", FIXTURE_MODELS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_round_trip_on_the_fixtures(path):
    scene = lcfact.read(path)
    f = lcfact.factorize(scene.cameras)
    assert f.ok.all()
    assert np.all(rel_err(f.as_matrix(), scene.cameras) <= TOL)
    assert np.all(f.residual <= TOL)
    # and camera by camera through single Factors
    for i in range(len(f)):
        assert rel_err(lcfact.factorize(scene.cameras[i]).as_matrix(), scene.cameras[i]) <= TOL


def test_mixed_classes(rng):
    """Mixed stacks: every name is a key, NaN where a camera's class lacks it."""
    p = mixed(rng)
    f = lcfact.factorize(p)
    assert list(f.kind) == ["pinhole", "affine", "affine", "pinhole", "general", "general",
                            "invalid", "pinhole"]
    assert list(f.ok) == [True] * 6 + [False, True]
    assert f.error[6] == "the matrix is zero"
    for i, kind in enumerate(f.kind):
        own = set(lcfact.PARAM_NAMES[kind]) if kind != "invalid" else set()
        for name, v in f.params.items():
            assert np.isfinite(v[i]) == (name in own), (i, kind, name)
    assert np.all(np.isfinite(f.derived["c"][f.ok]))
    assert np.isnan(f.derived["d"][1]) and np.isfinite(f.derived["d"][0])
    assert set(f.perm[f.kind == "general"]) <= {0, 1, 2}
    assert np.all(f.perm[f.kind != "general"] == -1)
    ok = f.ok
    assert np.all(rel_err(f.as_matrix()[ok], p[ok]) <= TOL)
    assert np.isnan(f.as_matrix()[6]).all() and np.isnan(f.scale[6])
    assert np.isnan(f.residual[6])
    assert f[6].ok is False and f[6].kind == "invalid"
    # the composition: three2two @ C is the camera up to its scale, two2three lifts pixels
    c = f.compose()
    np.testing.assert_allclose(c.camera[ok] * f.scale[ok, None, None], f.as_matrix()[ok])
    np.testing.assert_allclose(np.einsum("nij,njk->nik", c.three2two[ok], c.two2three[ok]),
                               np.broadcast_to(np.eye(3), (7, 3, 3)), atol=1e-9)
    pin = f.kind == "pinhole"
    assert np.isfinite(c.centre[pin]).all() and np.isnan(c.centre[~pin]).all()
    np.testing.assert_allclose(np.linalg.norm(c.normal[ok], axis=1), 1.0)


def test_refused_under_the_minus_mirror():
    p = np.stack([refused_camera(), refused_camera() + 1e-3])
    f = lcfact.factorize(p, mirror="minus")
    assert list(f.ok) == [False, True]
    assert f.kind[0] == "pinhole" and "mirror 'minus' is undefined" in f.error[0]
    assert np.isnan(f.as_matrix()[0]).all() and np.isnan(f.krt().K[0]).all()
    assert f.mirror is lcfact.Mirror.MINUS and f.f_sign is lcfact.FSign.NEGATIVE
    assert lcfact.factorize(p[0]).ok is True  # the plus mirror is defined everywhere


@pytest.mark.parametrize("mirror", ["plus", "minus"])
@pytest.mark.parametrize("f_sign", ["negative", "positive"])
def test_conventions(rng, mirror, f_sign):
    p, *_ = pinhole_cameras(rng, 20)
    f = lcfact.factorize(p, mirror=mirror, f_sign=f_sign)
    assert f.mirror.value == mirror and f.f_sign.value == f_sign
    assert np.all(np.sign(f.params["f"]) == (-1 if f_sign == "negative" else 1))
    assert np.all(rel_err(f.as_matrix(), p) <= TOL)
    np.testing.assert_array_equal(f.as_matrix(),
                                  lcfact.factorize(p, mirror=mirror, f_sign=f_sign,
                                                   jit=False).as_matrix())


# ------------------------------------------------------------------------- from_params


def same_numbers(a: lcfact.Factors, b: lcfact.Factors) -> None:
    assert list(a.kind) == list(b.kind)
    for name in lcfact.PARAMETERS:
        np.testing.assert_array_equal(a.params[name], b.params[name], err_msg=name)
    for name in lcfact.DERIVED:
        np.testing.assert_array_equal(a.derived[name], b.derived[name], err_msg=name)
    np.testing.assert_array_equal(a.scale, b.scale)
    np.testing.assert_array_equal(a.perm, b.perm)


@pytest.mark.parametrize("mirror", ["plus", "minus"])
@pytest.mark.parametrize("f_sign", ["negative", "positive"])
def test_from_params_is_the_inverse(rng, mirror, f_sign):
    p = mixed(rng)
    f = lcfact.factorize(p, mirror=mirror, f_sign=f_sign)[lcfact.factorize(p).ok]
    g = lcfact.Factors.from_params(f.kind, f.params, f.scale, c=f.derived["c"], perm=f.perm,
                                   mirror=f.mirror, f_sign=f.f_sign)
    assert not g.single and g.ok.all() and np.all(g.residual == 0)
    assert g.error == (None,) * len(f)
    np.testing.assert_array_equal(g.as_matrix(), f.as_matrix())  # the same arithmetic
    same_numbers(g, f)
    assert np.all(rel_err(g.as_matrix(), p[lcfact.factorize(p).ok]) <= TOL)
    # the image plane's side is derived from the parameters alone
    doc_f, doc_g = json.loads(f.to_json()), json.loads(g.to_json())
    for a, b in zip(doc_f["images"], doc_g["images"], strict=True):
        assert a["image_plane_in_front"] == b["image_plane_in_front"]
        assert a["params"] == b["params"] and a["derived"] == b["derived"]
    # factorizing the rebuilt cameras gives the parameters back
    h = lcfact.factorize(g.as_matrix(), mirror=mirror, f_sign=f_sign)
    for name in lcfact.PARAMETERS:
        np.testing.assert_allclose(h.params[name], f.params[name], rtol=1e-9, atol=1e-9,
                                   err_msg=name)


@pytest.mark.parametrize("path", [HOUSE, DINO], ids=["house", "dino"])
def test_from_params_without_c(path):
    """Without ``c`` it is computed from r: the fixtures still round trip to 1e-12."""
    scene = lcfact.read(path)
    f = lcfact.factorize(scene.cameras)
    g = lcfact.Factors.from_params(f.kind, f.params, f.scale)
    assert np.all(rel_err(g.as_matrix(), scene.cameras) <= TOL)
    # c = sqrt((1 - r)(1 + r)) errs by a few eps / c (the house: c ~ 1; the dino: c >= 0.046)
    c = f.derived["c"]
    assert np.all(np.abs(g.derived["c"] - c) <= 4 * np.finfo(float).eps / c)


def test_from_params_single_and_broadcast():
    p = refused_camera()
    f = lcfact.factorize(p)
    own = {k: f.params[k] for k in lcfact.PARAM_NAMES["pinhole"]}
    g = lcfact.Factors.from_params("pinhole", own, f.scale, c=f.derived["c"])
    assert g.single and g.kind == "pinhole" and g.as_matrix().shape == (3, 4)
    np.testing.assert_array_equal(g.as_matrix(), f.as_matrix())
    np.testing.assert_equal(g.params, f.params)
    assert lcfact.Factors.from_params("pinhole", own).scale == 1.0
    # a str kind and scalars broadcast against (N,) arrays
    two = {**own, "u": [own["u"], own["u"] + 10.0]}
    h = lcfact.Factors.from_params("pinhole", two, f.scale)
    assert len(h) == 2 and list(h.kind) == ["pinhole"] * 2
    np.testing.assert_allclose(h.as_matrix()[0], p, rtol=0, atol=TOL * np.abs(p).max())


def test_from_params_errors(rng):
    f = lcfact.factorize(mixed(rng))
    ok = f[f.ok]
    pin = f[f.kind == "pinhole"]
    own = {k: pin.params[k] for k in lcfact.PARAM_NAMES["pinhole"]}
    cases = [
        (dict(kind="pinhole", params={**own, "focal": 1.0}), "Unknown parameter(s) 'focal'"),
        (dict(kind="affine", params=own), "`params` of affine cameras: missing rho"),
        (dict(kind="invalid", params=own),
         "Expected `kind` to be pinhole, affine or general, got 'invalid'"),
        (dict(kind=ok.kind, params=ok.params, scale=ok.scale),
         "general cameras need `perm` (0, 1 or 2)"),
        (dict(kind=ok.kind, params=ok.params, scale=ok.scale, perm=3),
         "Expected `perm` to be 0, 1 or 2, got"),
        (dict(kind="pinhole", params=own, f_sign="positive"),
         "Expected `params['f']` to be positive (f_sign='positive'), got"),
        (dict(kind="pinhole", params={**own, "r": own["r"] + 2}),
         "Expected `params['r']` to be in [0, 1], got"),
        (dict(kind="pinhole", params={**own, "u": np.nan}),
         "Expected `params['u']` to be finite for pinhole cameras, got"),
        (dict(kind="pinhole", params=own, scale=0.0),
         "Expected `scale` to be finite and non-zero, got"),
        (dict(kind="pinhole", params=own, scale=np.ones(2)),
         "Expected every array of shape (N,) to have the same N"),
        (dict(kind="pinhole", params={**own, "f": np.ones((3, 1))}),
         "Expected `params['f']` to have shape () or (N,), got (3, 1)"),
        (dict(kind="pinhole", params=own, c=-1.0), "Expected `c` to be finite and >= 0"),
        (dict(kind="pinhole", params={**own, "f": "x"}),
         "Expected `params['f']` to be numbers"),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError) as exc:
            lcfact.Factors.from_params(**kwargs)
        assert str(exc.value).startswith(message), (kwargs.keys(), str(exc.value))


# --------------------------------------------------------------------------------- KRt


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_krt(rng, sign):
    p, k_true, r_true, c_true, _ = pinhole_cameras(rng, 50)
    p = sign * p
    k = lcfact.factorize(p).krt()
    np.testing.assert_allclose(np.linalg.det(k.R), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", k.R, k.R),
                               np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    assert np.all(np.tril(k.K, -1) == 0) and np.all(np.diagonal(k.K, axis1=1, axis2=2) > 0)
    np.testing.assert_array_equal(k.K[:, 2, 2], 1.0)
    rebuilt = k.scale[:, None, None] * (k.K @ np.concatenate([k.R, k.t[:, :, None]], axis=2))
    assert np.all(rel_err(rebuilt, p) <= 1e-10)
    np.testing.assert_allclose(k.centre, c_true, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(k.K, k_true / k_true[:, 2:3, 2:3], rtol=1e-8, atol=1e-6)


@pytest.mark.parametrize("path", [HOUSE, *COLMAP_MODELS[:1]], ids=["house", "bartoszek"])
def test_krt_on_the_fixtures(path):
    scene = lcfact.read(path)
    k = lcfact.factorize(scene.cameras).krt()
    np.testing.assert_allclose(np.linalg.det(k.R), 1.0, atol=1e-12)
    rebuilt = k.scale[:, None, None] * (k.K @ np.concatenate([k.R, k.t[:, :, None]], axis=2))
    assert np.all(rel_err(rebuilt, scene.cameras) <= TOL)


def test_krt_is_nan_for_parallel_cameras(rng):
    f = lcfact.factorize(mixed(rng))
    k = f.krt()
    pin = f.kind == "pinhole"
    for a in (k.K, k.R, k.t, k.centre, k.scale):
        assert np.isfinite(a[pin]).all() and np.isnan(a[~pin]).all()
    assert np.isnan(f[1].krt().K).all()  # a single affine camera: NaN, not raised


# ------------------------------------------------------------------------------ JSON


@pytest.mark.parametrize("options", [[], ["--krt", "--matrices"], ["--mirror", "minus",
                                                                    "--f-sign", "positive"]])
def test_to_json_is_what_the_cli_writes(options):
    result = CliRunner().invoke(cli, ["factorize", str(HOUSE), *options])
    assert result.exit_code == 0, result.output
    scene = lcfact.read(str(HOUSE))
    conv = {o.lstrip("-").replace("-", "_"): v for o, v in zip(options[::2], options[1::2],
                                                               strict=True)
            if o in ("--mirror", "--f-sign")}
    f = lcfact.factorize(scene.cameras, **conv)
    assert f.to_json(scene, krt="--krt" in options, matrices="--matrices" in options) \
        == result.stdout


def test_to_json_without_a_scene(rng, tmp_path):
    p = mixed(rng)
    f = lcfact.factorize(p)
    doc = json.loads(f.to_json())
    assert doc["schema"] == "lcfact.factors/2"
    assert doc["input"] == {"path": None, "format": "camlist"}
    assert [c["name"] for c in doc["images"]] == [f"cam{i}" for i in range(8)]
    assert [c["class"] for c in doc["images"]] == list(f.kind)
    assert doc["images"][6]["status"] == "invalid"
    assert doc["summary"]["classes"] == {"pinhole": 3, "affine": 2, "general": 2, "invalid": 1,
                                       "refused": 0}
    names = [f"v{i}" for i in range(8)]
    assert [c["name"] for c in json.loads(f.to_json(names=names))["images"]] == names
    # read back as a factors file: the cameras are rebuilt from the stored factors
    (tmp_path / "f.json").write_text(f.to_json())
    scene = lcfact.read(tmp_path / "f.json")
    assert scene.format == "factors"
    ok = f.ok
    assert np.all(rel_err(scene.cameras[ok], p[ok]) <= TOL)
    single = json.loads(f[0].to_json())
    assert len(single["images"]) == 1 and single["images"][0]["name"] == "cam0"
    with pytest.raises(ValueError, match="Expected `names` to have 8 entries, got 2"):
        f.to_json(names=["a", "b"])
    with pytest.raises(ValueError, match="Expected `scene` to have 8 camera"):
        f.to_json(lcfact.read(HOUSE))


# ------------------------------------------------------------------- triangulation


@pytest.fixture(scope="module")
def house():
    scene = lcfact.read(HOUSE)
    return scene, lcfact.factorize(scene.cameras)


def test_triangulate_and_report_the_house(house):
    scene, f = house
    tri = lcfact.triangulate(scene, f, refine=True)
    assert isinstance(tri, lcfact.Triangulation)
    t, m = scene.num_tracks, scene.num_observations
    assert (t, m) == (672, 2846)
    assert tri.xyz.shape == (t, 3) and tri.status.shape == (t,) and tri.error.shape == (m,)
    assert tri.refined is not None and tri.refined.xyz.shape == (t, 3)
    assert tri.refined_error is not None and tri.refined_error.shape == (m,)
    assert set(tri.status) == {"ok"}
    assert np.nanmean(tri.error) == pytest.approx(0.374, abs=1e-3)
    rep = lcfact.report(scene, f, tri, per_image=True, worst=3)
    assert isinstance(rep, lcfact.Report)
    assert rep.counts.points == 672 and rep.counts.triangulated == 672
    doc = json.loads(dumps(rep.to_json()))
    assert doc["schema"] == "lcfact.triangulation/2"
    assert doc["reprojection"]["symmedian"]["mean"] == pytest.approx(np.nanmean(tri.error),
                                                                     rel=1e-12)
    assert len(doc["per_image"]) == 10 and len(doc["worst"]) == 3
    # the same report as the CLI's
    result = CliRunner().invoke(cli, ["triangulate", str(HOUSE), "--refine", "--json",
                                      "--per-image", "--worst", "3"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == doc


def test_triangulate_takes_a_factorization_too(house):
    scene, f = house
    a = lcfact.triangulate(scene, f)
    b = lcfact.triangulate(scene, f.factorization)
    np.testing.assert_array_equal(a.xyz, b.xyz)
    assert a.refined is None and a.refined_error is None


def test_triangulate_needs_one_camera_per_view(house):
    scene, f = house
    with pytest.raises(ValueError, match=r"one camera per view of `scene` \(10\), got 3"):
        lcfact.triangulate(scene, f[:3])
    with pytest.raises(ValueError, match=r"one camera per view of `scene` \(10\), got 1"):
        lcfact.triangulate(scene, f[0])
    tri = lcfact.triangulate(scene, f)
    with pytest.raises(ValueError, match="one camera per view"):
        lcfact.report(scene, f[:3], tri)


def test_read_scene_is_an_alias():
    assert lcfact.read_scene is lcfact.read
    scene = lcfact.read_scene(str(HOUSE), "vgg")
    assert isinstance(scene, lcfact.Scene) and scene.cameras.shape == (10, 3, 4)
    assert lcfact.read(HOUSE).names == scene.names  # a Path works too


def test_the_readme_example_runs(monkeypatch):
    """The README's "Library" section, run as it stands (from the repository root)."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Library\n", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md (Library)", "exec"), {})
