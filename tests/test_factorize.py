"""LC factorization: round trips, classes, conventions, the literal factor chain."""

from __future__ import annotations

import os

import numpy as np
import pytest
from conftest import affine_cameras, general_cameras, pinhole_cameras, random_rotations
from hypothesis import given, settings
from hypothesis import strategies as st

from lcfact.geometry.factorize import (
    PARAM_NAMES,
    classify,
    compose,
    conditioning,
    edge_warnings,
    rebuild,
)
from lcfact.geometry.factors import build_factors
from lcfact.kernels.factorize import factorize

TOL = 1e-12
PROPERTY_EXAMPLES = int(os.environ.get("LCFACT_PROPERTY_EXAMPLES", "300"))
MODES = [("plus", "negative"), ("plus", "positive"), ("minus", "negative"),
         ("minus", "positive")]


def rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))


def rebuilt(fact, kind: str) -> np.ndarray:
    sel = fact.ok & (fact.kind == kind)
    vals = {k: fact.values[k][sel] for k in PARAM_NAMES[kind] + ("c",)}
    return rebuild(kind, vals, fact.scale[sel], perm=fact.perm[sel], mirror=fact.mirror)


# --------------------------------------------------------------------------- 1e5 per class


@pytest.mark.parametrize("mirror,f_sign", MODES)
def test_100k_pinhole_round_trip(rng, mirror, f_sign):
    p, *_ = pinhole_cameras(rng, 100_000)
    fact = factorize(p, mirror=mirror, f_sign=f_sign)
    assert (fact.kind == "pinhole").all()
    assert fact.ok.all()
    assert rel(rebuilt(fact, "pinhole"), p).max() <= TOL
    assert np.nanmax(fact.residual) <= TOL


@pytest.mark.parametrize("mirror", ["plus", "minus"])
@pytest.mark.parametrize("kind,make", [("affine", affine_cameras), ("general", general_cameras)])
def test_100k_parallel_round_trip(rng, kind, make, mirror):
    p = make(rng, 100_000)
    fact = factorize(p, mirror=mirror)
    assert (fact.kind == kind).all()
    assert rel(rebuilt(fact, kind), p).max() <= TOL
    if kind == "affine":
        assert (fact.values["sigma"] > 0).all()  # the paper's convention, docs/conventions.md §2.3
    else:
        assert set(np.unique(fact.perm)) == {0, 1, 2}
        assert (np.abs(fact.values["lambda1"]) <= 1).all()  # pivoting, docs/conventions.md §4
        assert (np.abs(fact.values["lambda2"]) <= 1).all()


# --------------------------------------------------------------------------- hypothesis

finite = st.floats(-1.0, 1.0, allow_nan=False)
quat = st.tuples(finite, finite, finite, finite).filter(lambda q: sum(x * x for x in q) > 1e-6)
special_rot = st.sampled_from([
    np.eye(3),                                   # r = 0, n = +e3
    np.diag([1.0, -1.0, -1.0]),                  # r = 0, n = -e3 before normalization
    np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]]) @ np.diag([1, 1, -1.0]),  # r = 1
    np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]),                           # r = 1, n_y
    np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]),                           # r = 1, n = e1
])
scale = st.tuples(st.sampled_from([-1.0, 1.0]), st.floats(-6, 6)).map(lambda t: t[0] * 10**t[1])


def rot_from(q) -> np.ndarray:
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@settings(max_examples=PROPERTY_EXAMPLES, deadline=None, derandomize=True)
@given(
    rot=st.one_of(quat.map(rot_from), special_rot),
    f=st.floats(1, 1e4), aspect=st.floats(0.3, 3), skew=st.floats(-0.3, 0.3),
    pp=st.tuples(st.floats(-2e3, 2e3), st.floats(-2e3, 2e3)),
    centre=st.tuples(*[st.floats(-1e3, 1e3)] * 3),
    s=scale, mode=st.sampled_from(MODES),
)
def test_pinhole_round_trip_property(rot, f, aspect, skew, pp, centre, s, mode):
    k = np.array([[f * aspect, f * skew, pp[0]], [0, f, pp[1]], [0, 0, 1]])
    c = np.array(centre)
    p = s * k @ np.hstack([rot, -(rot @ c)[:, None]])
    fact = factorize(p, mirror=mode[0], f_sign=mode[1])
    assert fact.kind[0] == "pinhole"
    if fact.error[0] is not None:  # minus mirror, r = 0 and d != 0: refused, not wrong
        assert mode[0] == "minus" and fact.values["r"][0] != fact.values["r"][0]
        return
    assert rel(rebuilt(fact, "pinhole"), p[None]).max() <= TOL
    np.testing.assert_allclose(
        [fact.values["x_s"][0], fact.values["y_s"][0], fact.values["z_s"][0]], c,
        rtol=1e-9, atol=1e-9 * max(1.0, np.abs(c).max()),
    )
    assert fact.values["c"][0] >= 0


@settings(max_examples=PROPERTY_EXAMPLES, deadline=None, derandomize=True)
@given(
    rot=st.one_of(quat.map(rot_from), special_rot),
    sx=st.floats(0.01, 1e3), sy=st.floats(0.01, 1e3), skew=st.floats(-100, 100),
    t=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
    s=scale, mirror=st.sampled_from(["plus", "minus"]), general=st.booleans(),
    g=st.lists(st.floats(-10, 10), min_size=9, max_size=9),
)
def test_parallel_round_trip_property(rot, sx, sy, skew, t, s, mirror, general, g):
    a2 = np.array([[sx, skew], [0, sy]]) @ rot[:2]
    p = s * np.vstack([np.hstack([a2, np.array(t)[:, None]]), [0, 0, 0, 1]])
    kind = "affine"
    if general:
        gm = np.array(g).reshape(3, 3)
        if abs(np.linalg.det(gm)) < 1e-3 or np.abs(gm[2, :2]).max() < 1e-3:
            return
        p = gm @ p
        kind = classify(p)[0][0]
        if kind == "invalid":  # G made P numerically rank-deficient: nothing to round-trip
            return
    fact = factorize(p, mirror=mirror)
    warned = edge_warnings(fact.kind, conditioning(p))[0]
    assert fact.kind[0] == kind or (warned and {kind, fact.kind[0]} == {"pinhole", "general"})
    kind = fact.kind[0]
    if warned:  # at a class edge: the residual is reported, and so is the warning
        assert np.isfinite(fact.residual[0])
        return
    # a backward-stable round trip errs by ~eps * cond(P): allow for ill-conditioned draws
    tol = TOL * max(1.0, np.linalg.cond(p) / 1e3)
    assert rel(rebuilt(fact, kind), p[None]).max() <= tol


# --------------------------------------------------------------------------- intrinsics


def test_recovers_true_intrinsics(rng):
    from lcfact.geometry.krt import from_lc

    p, k, r, c, s = pinhole_cameras(rng, 20_000)
    for mirror, f_sign in MODES:
        fact = factorize(p, mirror=mirror, f_sign=f_sign)
        lc = from_lc(fact.values, fact.scale, mirror)
        assert (rel(lc.K, k) <= 1e-12).all()
        assert np.abs(lc.R - r).max() <= 1e-10
        assert np.allclose(np.linalg.det(lc.R), 1.0, atol=1e-12)
        np.testing.assert_allclose(lc.scale, s, rtol=1e-12)
        np.testing.assert_allclose(lc.centre, c, rtol=1e-9, atol=1e-9)


def test_f_sign_flips_f_and_alpha_only(rng):
    p, *_ = pinhole_cameras(rng, 2000)
    neg = factorize(p, f_sign="negative")
    pos = factorize(p, f_sign="positive")
    np.testing.assert_allclose(neg.values["f"], -pos.values["f"], rtol=1e-15)
    for key in ("sigma", "tau", "u", "v", "x_s", "r", "theta"):
        np.testing.assert_allclose(neg.values[key], pos.values[key], rtol=1e-12, atol=1e-12)
    dalpha = np.angle(np.exp(1j * (neg.values["alpha"] - pos.values["alpha"])))
    np.testing.assert_allclose(np.abs(dalpha), np.pi, atol=1e-12)
    assert (neg.in_front != pos.in_front).all()


def test_sigma_sign_is_det_mn_over_f2(rng):
    p, *_ = pinhole_cameras(rng, 2000)
    s = np.sign(p[:, 2, 2])  # n_z >= 0 orientation of the sampled rows (n_z != 0 a.s.)
    det_mn = np.linalg.det(p[:, :, :3] * (s / np.linalg.norm(p[:, 2, :3], axis=1))[:, None,
                                                                                      None])
    for mirror, sign in (("plus", 1.0), ("minus", -1.0)):
        v = factorize(p, mirror=mirror).values
        np.testing.assert_allclose(v["sigma"], sign * det_mn / v["f"] ** 2, rtol=1e-9)


def test_image_plane_in_front_rule():
    # A camera looking down +z from the origin: the scene is at z > 0.
    p = np.array([[800.0, 0, 320, 0], [0, 800, 240, 0], [0, 0, 1, 0]])
    fact = factorize(p)  # f < 0
    assert fact.in_front[0] == 1
    comp = compose("pinhole", {k: fact.values[k] for k in PARAM_NAMES["pinhole"] + ("c",)})
    x = comp.two2three[0] @ np.array([320.0, 240, 1])
    assert x[2] / x[3] > 0  # the principal point's 3D image lies in front
    assert factorize(p, f_sign="positive").in_front[0] == 0


# --------------------------------------------------------------------------- the literal chain


@pytest.mark.parametrize("mirror", ["plus", "minus"])
def test_literal_chain_equals_closed_form(rng, mirror):
    p, *_ = pinhole_cameras(rng, 3000)
    cases = {"pinhole": p, "affine": affine_cameras(rng, 3000), "general": general_cameras(rng,
                                                                                          3000)}
    for kind, cams in cases.items():
        fact = factorize(cams, mirror=mirror)
        vals = {k: fact.values[k] for k in PARAM_NAMES[kind] + ("c",)}
        fac = build_factors(kind, vals, perm=fact.perm, mirror=mirror)
        comp = compose(kind, vals, perm=fact.perm, mirror=mirror)
        if kind == "pinhole":
            chain = (fac["8_translation"] @ fac["7_shearing"] @ fac["6_scaling"]
                     @ fac["5_rotation"] @ fac["4_translation"] @ fac["3_cutting"]
                     @ fac["2_reflection"])
            proj = fac["1_central_projection"]
            inv = fac["2_reflection"] @ fac["3_cutting"].transpose(0, 2, 1) @ np.linalg.inv(
                fac["8_translation"] @ fac["7_shearing"] @ fac["6_scaling"]
                @ fac["5_rotation"] @ fac["4_translation"])
        else:
            chain = (fac["6_translation"] @ fac["5_shearing"] @ fac["4_scaling"]
                     @ fac["3_rotation"] @ fac["2_cutting"] @ fac["1_reflection"])
            proj = fac["0_parallel_projection"]
            inv = fac["1_reflection"] @ fac["2_cutting"].transpose(0, 2, 1) @ np.linalg.inv(
                fac["6_translation"] @ fac["5_shearing"] @ fac["4_scaling"]
                @ fac["3_rotation"])
            if kind == "general":
                chain = fac["Pi"] @ np.linalg.inv(fac["E"]) @ chain
                inv = inv @ fac["E"] @ fac["Pi"]
        # r -> 0 makes the minus mirror's translation ill-conditioned (docs/conventions.md §2.5)
        tol = 1e-9 if mirror == "minus" else 1e-12
        assert rel(fact.scale[:, None, None] * (chain @ proj), cams).max() <= tol
        assert rel(chain @ proj, comp.camera).max() <= tol
        assert rel(inv, comp.two2three).max() <= tol
        eye = comp.three2two @ comp.two2three
        size = np.linalg.norm(comp.three2two, axis=(1, 2)) * np.linalg.norm(comp.two2three,
                                                                             axis=(1, 2))
        assert (np.abs(eye - np.eye(3)).max(axis=(1, 2)) <= 1e-12 * size).all()
        # the factors are what the paper says they are
        if kind == "pinhole":
            refl = fac["2_reflection"]
            assert np.allclose(refl @ refl, np.eye(4), atol=1e-9)  # involutory
            cp = fac["1_central_projection"]
            assert np.allclose(cp @ cp, cp, atol=1e-6 * np.abs(cp).max())  # a projection


# --------------------------------------------------------------------------- classes and edges


def test_classes_and_invalid_reasons():
    pin = np.array([[800.0, 0, 320, 1], [0, 800, 240, 2], [0, 0, 1, 3]])
    aff = np.array([[1.0, 2, 3, 4], [0, 1, 5, 6], [0, 0, 0, 2]])
    gen = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 1]])
    rank2 = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 0]])
    nan = pin.copy()
    nan[0, 0] = np.nan
    zero = np.zeros((3, 4))
    kind, reason = classify(np.stack([pin, aff, gen, rank2, nan, zero]))
    assert list(kind) == ["pinhole", "affine", "general", "invalid", "invalid", "invalid"]
    assert reason[:3] == (None, None, None)
    assert reason[3].startswith("rank P < 3")
    assert reason[4] == "the matrix has non-finite entries"
    assert reason[5] == "the matrix is zero"
    fact = factorize(np.stack([pin, rank2]))
    assert fact.ok.tolist() == [True, False]
    assert np.isnan(fact.values["f"][1]) and np.isnan(fact.residual[1])


def test_minus_mirror_refused_per_camera_where_undefined():
    r0 = np.array([[800.0, 0, 320, 10], [0, 800, 240, 20], [0, 0, 1, 5]])  # r = 0, d != 0
    tilted = np.array([[800.0, 0, 320, 10], [0, 800, 240, 20], [0, 0.6, 0.8, 5]])
    fact = factorize(np.stack([r0, tilted]), mirror="minus")
    assert fact.error[0].startswith("mirror 'minus' is undefined")
    assert fact.error[1] is None
    assert factorize(r0, mirror="plus").ok.all()
    # affine cameras with r = 0 use the r -> 0 limit of the minus reflection
    # (docs/conventions.md §2.5)
    aff = np.array([[1.0, 0, 0, 4], [0, 1, 0, 6], [0, 0, 0, 1]])
    fa = factorize(aff, mirror="minus")
    assert fa.ok.all() and fa.residual[0] <= 1e-15


@pytest.mark.parametrize("shape", [(3, 4), (1, 3, 4), (2, 5, 3, 4)])
def test_shapes(rng, shape):
    p, *_ = pinhole_cameras(rng, int(np.prod(shape[:-2])) if len(shape) > 2 else 1)
    fact = factorize(p.reshape(shape))
    assert len(fact) == (int(np.prod(shape[:-2])) if len(shape) > 2 else 1)


def test_bad_shape_message():
    with pytest.raises(ValueError, match=r"Expected `cameras` to have shape \(3, 4\) or "
                                         r"\(\.\.\., 3, 4\), got \(4, 4\)"):
        factorize(np.eye(4))


def test_mixed_batch_keeps_order(rng):
    p, *_ = pinhole_cameras(rng, 5)
    mixed = np.concatenate([p[:2], affine_cameras(rng, 2), general_cameras(rng, 2), p[2:]])
    fact = factorize(mixed)
    assert list(fact.kind) == ["pinhole"] * 2 + ["affine"] * 2 + ["general"] * 2 + \
        ["pinhole"] * 3
    assert np.nanmax(fact.residual) <= TOL


def test_near_unit_r_and_tiny_r(rng):
    """r within 1e-15..1e-3 of 1 and of 0 (the hardest modes of the errata's verification run)."""
    n = 5000
    k = np.diag([1000.0, 1000, 1])
    out = []
    for eps in 10 ** rng.uniform(-15, -3, n):
        for nz in (eps, np.sqrt(1 - eps**2), -eps):
            rot = random_rotations(rng, 1)[0]
            # replace the third row by a unit vector with the wanted n_z, re-orthonormalize
            row3 = np.array([np.sqrt(max(0.0, 1 - nz * nz)), 0.0, nz])
            r1 = np.cross(row3, rot[0])
            r1 /= np.linalg.norm(r1)
            r = np.array([np.cross(r1, row3), r1, row3])
            out.append(k @ np.hstack([r, rng.normal(size=(3, 1))]))
        if len(out) >= n:
            break
    p = np.array(out)
    for mirror in ("plus", "minus"):
        fact = factorize(p, mirror=mirror)
        ok = fact.ok
        exact_r0 = np.hypot(p[:, 2, 0], p[:, 2, 1]) == 0
        if mirror == "plus":
            assert ok.all()
        else:  # refused exactly where r == 0 (n_z rounded to 1), and only there
            assert (~ok == exact_r0).all() and exact_r0.any()
        assert rel(rebuilt(fact, "pinhole"), p[ok & (fact.kind == "pinhole")]).max() <= TOL
