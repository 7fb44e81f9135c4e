"""The public Python API: read, factorize, triangulate, report.

Modelled on scipy's ``Rotation``: :func:`factorize` takes one camera ``(3, 4)`` or a stack
``(N, 3, 4)`` and gives back one :class:`Factors` object, single in, single out; a stack is
indexable like an array (``f[3]``, ``f[mask]``, ``f[1:4]``, ``len(f)``);
:meth:`Factors.from_params` and :meth:`Factors.as_matrix` are each other's inverse.

Every function here wraps the layer that does the work (``lcfact.io``, ``lcfact.kernels``,
``lcfact.reports``); the CLI calls those layers directly. Readers are imported when first
called, so ``import lcfact`` loads numpy, the maths and the report objects only.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, SupportsIndex

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lcfact.conventions import FSign, Mirror
from lcfact.geometry.factorize import (
    DERIVED_NAMES,
    PARAM_NAMES,
    VALUE_NAMES,
    Composition,
    Factorization,
    class_counts,
    compose,
    derived,
    rebuild,
)
from lcfact.geometry.krt import KRt, from_lc
from lcfact.kernels.factorize import factorize as _factorize
from lcfact.kernels.triangulate import Triangulation
from lcfact.kernels.triangulate import triangulate as _triangulate
from lcfact.reports.triangulation import Report, build_report
from lcfact.scene import Scene
from lcfact.types import F64, I64
from lcfact.words import counted

Index = SupportsIndex | slice | Sequence[int] | Sequence[bool] | NDArray[np.integer[Any]] | \
    NDArray[np.bool_]
"""What indexes a stack of :class:`Factors`, as a 1-D array is indexed."""

__all__ = [
    "DERIVED",
    "PARAMETERS",
    "Factors",
    "factorize",
    "read",
    "read_scene",
    "report",
    "triangulate",
]

CLASSES = ("pinhole", "affine", "general")
"""The classes of cameras that have LC factors (``invalid`` cameras have none)."""

PARAMETERS: tuple[str, ...] = tuple(dict.fromkeys(
    name for names in PARAM_NAMES.values() for name in names))
"""Every parameter name of every class, the keys of :attr:`Factors.params`: the pinhole
names, then those only affine or general cameras have (``rho``, ``lambda1``, ``lambda2``)."""

DERIVED: tuple[str, ...] = tuple(dict.fromkeys(
    name for names in DERIVED_NAMES.values() for name in names))
"""The derived quantities, the keys of :attr:`Factors.derived`: ``c`` (= n_z, every class),
``d``, ``u_s``, ``v_s`` (pinhole cameras)."""


def read(path: str | os.PathLike[str], format: str | None = None) -> Scene:
    """Read a COLMAP model, a VGG data set, a Bundler, NVM, OpenMVG or transforms.json file,
    a camera list or a factors JSON.

    Parameters
    ----------
    path : str or path-like
        A file, a folder, a VGG file prefix, or ``"-"`` for standard input.
    format : str, optional
        One of ``lcfact.conventions.INPUT_FORMATS`` ("colmap", "vgg", "bundler", "nvm",
        "openmvg", "transforms", "camlist", "factors"). Default: detected from ``path``.

    Returns
    -------
    Scene
        Cameras ``(N, 3, 4)``, observations ``(M,)``, the input's points ``(T, 3)``.

    Raises
    ------
    lcfact.errors.InputError
        For input that cannot be read, with the file and line or record.

    Examples
    --------
    >>> scene = lcfact.read("fixtures/vgg-house")
    >>> scene.cameras.shape
    (10, 3, 4)
    """
    from lcfact.io import read_scene as _read

    return _read(os.fspath(path), format)


read_scene = read
"""Alias of :func:`read`."""


# ------------------------------------------------------------------------------- Factors


def _take(factorization: Factorization, idx: I64) -> Factorization:
    """The cameras ``idx`` (K,) of ``factorization``."""
    return Factorization(
        kind=factorization.kind[idx],
        values={k: v[idx] for k, v in factorization.values.items()},
        perm=factorization.perm[idx],
        scale=factorization.scale[idx],
        residual=factorization.residual[idx],
        in_front=factorization.in_front[idx],
        error=tuple(factorization.error[i] for i in idx),
        mirror=factorization.mirror,
        f_sign=factorization.f_sign,
    )


def _by_class(factorization: Factorization) -> Iterator[tuple[str, I64, dict[str, F64]]]:
    """Per class with factors: the cameras' indices and their parameters and ``c``."""
    ok = factorization.ok
    for kind in CLASSES:
        idx = np.flatnonzero(ok & (factorization.kind == kind))
        if len(idx):
            yield kind, idx, {k: factorization.values[k][idx] for k in PARAM_NAMES[kind] + ("c",)}


@dataclass(frozen=True, eq=False, repr=False)
class Factors:
    """LC factors of one camera or of a stack of N cameras.

    Made by :func:`factorize` and :meth:`from_params`, not directly. Like scipy's
    ``Rotation``, one object holds either a single camera (from a ``(3, 4)`` matrix or
    scalar parameters) or a stack; properties and methods of a single one drop the leading
    dimension, and ``len``, indexing and iteration raise ``TypeError`` for it. A stack is
    indexed like a 1-D array: an integer gives a single camera, a slice, a boolean mask or
    an integer array a stack.

    Cameras without factors (``invalid``: rank P < 3 or non-finite; ``refused``: the
    ``minus`` mirror is undefined for them) are kept in place: ``ok`` is False, ``error``
    says why, and their numbers are NaN.

    Notes
    -----
    Every camera is ``P = scale * three2two @ C``, ``C`` a 4x4 central (pinhole) or parallel
    (affine, general) projection. The conventions: ``mirror`` (plane of the reflection
    factor, ``pi + xoy`` or ``pi - xoy``), ``f_sign`` (sign of the oriented focal length),
    ``n_z >= 0`` and angles in radians; see docs/conventions.md.

    References
    ----------
    (2.3), (2.4), (2.11), (2.18).

    Examples
    --------
    >>> f = lcfact.factorize(scene.cameras)          # (10, 3, 4) -> 10 cameras
    >>> f[0].kind, f[0].params["f"]                   # a single camera: str, float
    ('pinhole', -672.7446174069768)
    >>> f[f.kind == "pinhole"].as_matrix().shape      # (N, 3, 4)
    (10, 3, 4)
    """

    _factorization: Factorization
    _cameras: F64
    _single: bool = False

    def __post_init__(self) -> None:
        n = len(self._factorization)
        if self._cameras.shape != (n, 3, 4) or (self._single and n != 1):
            raise ValueError(
                f"Expected {1 if self._single else n} camera(s) of shape (3, 4), got "
                f"{self._cameras.shape}")

    # -------------------------------------------------------------- single or stack

    @property
    def single(self) -> bool:
        """Whether this holds a single camera (made from a ``(3, 4)`` matrix)."""
        return self._single

    @property
    def factorization(self) -> Factorization:
        """The underlying :class:`lcfact.geometry.factorize.Factorization`, always a stack
        (N = 1 for a single camera); what the CLI and the kernels work with."""
        return self._factorization

    def __len__(self) -> int:
        if self._single:
            raise TypeError("Single Factors has no len().")
        return len(self._factorization)

    def __bool__(self) -> bool:
        """Always True, as for ``Rotation``: an empty stack is still a Factors object."""
        return True

    def __getitem__(self, key: Index) -> Factors:
        """Cameras of a stack: an integer gives a single camera, a slice, a boolean mask
        ``(N,)`` or an integer array ``(K,)`` a stack.

        Raises
        ------
        TypeError
            For a single camera.
        IndexError
            For an index out of range or a mask of the wrong length.
        """
        if self._single:
            raise TypeError("Single Factors is not subscriptable.")
        idx = np.arange(len(self._factorization))[key]  # numpy's rules and IndexErrors
        if np.ndim(idx) > 1:
            raise IndexError(f"Expected a 1-D index of a stack of {len(self)}, got {key!r}")
        if np.ndim(idx) == 0:
            pick = np.array([idx], dtype=np.int64)
            return Factors(_take(self._factorization, pick), self._cameras[pick], True)
        pick = np.asarray(idx, dtype=np.int64).ravel()
        return Factors(_take(self._factorization, pick), self._cameras[pick])

    def __iter__(self) -> Iterator[Factors]:
        if self._single:
            raise TypeError("Single Factors is not iterable.")
        for i in range(len(self._factorization)):
            yield self[i]

    def __repr__(self) -> str:
        f = self._factorization
        conventions = f"mirror={f.mirror.value!r}, f_sign={f.f_sign.value!r}"
        if self._single:
            what = str(f.kind[0]) if f.ok[0] else f"{f.kind[0]}, no factors"
            return f"Factors({what}, {conventions})"
        counts = ", ".join(f"{n} {k}" for k, n in class_counts(f.kind).items() if n)
        what = counted(len(f), "camera") + (f": {counts}" if counts else "")
        return f"Factors({what}, {conventions})"

    def _out(self, a: NDArray[Any]) -> Any:
        """``a`` (N, ...) as returned: without its leading axis for a single camera."""
        return a[0] if self._single else a

    # ------------------------------------------------------------------ the numbers

    @property
    def kind(self) -> NDArray[np.str_] | str:
        """Class of each camera: ``"pinhole"``, ``"affine"``, ``"general"`` or
        ``"invalid"``; ndarray of str, shape (N,), or str."""
        factorization = self._factorization
        return str(factorization.kind[0]) if self._single else factorization.kind.copy()

    @property
    def params(self) -> dict[str, F64] | dict[str, float]:
        """The LC parameters by name: ndarray, shape (N,), or float.

        Every name of every class (:data:`PARAMETERS`) is a key, whatever classes the
        cameras have, so a stack of mixed classes is one table: a camera's entry is NaN
        where its class has no such parameter (``rho`` of a pinhole camera, ``f`` of an
        affine one) and for every name where it has no factors. ``lcfact.PARAM_NAMES[kind]``
        lists a class's own names.
        """
        vals = self._factorization.values
        if self._single:
            return {k: float(vals[k][0]) for k in PARAMETERS}
        return {k: vals[k].copy() for k in PARAMETERS}

    @property
    def derived(self) -> dict[str, F64] | dict[str, float]:
        """Quantities derived from the parameters (:data:`DERIVED`): ndarray, shape (N,),
        or float; NaN where they do not apply.

        ``c`` is n_z, the z component of the image plane's unit normal (the projection
        direction of parallel cameras), exact where ``sqrt(1 - r**2)`` would lose digits;
        pinhole cameras also have ``d`` (the image plane is ``n.x + d = 0``), ``u_s`` and
        ``v_s`` (the centre in the frame of the reflection, (2.3)).
        """
        vals = self._factorization.values
        if self._single:
            return {k: float(vals[k][0]) for k in DERIVED}
        return {k: vals[k].copy() for k in DERIVED}

    @property
    def perm(self) -> I64 | int:
        """Row permutation of general cameras (0: I, 1: swap rows 2 and 3, 2: swap rows 1
        and 3), -1 for the other classes; ndarray of int, shape (N,), or int."""
        perm = self._factorization.perm
        return int(perm[0]) if self._single else perm.copy()

    @property
    def scale(self) -> F64 | float:
        """``P = scale * three2two @ C``; ndarray, shape (N,), or float; NaN without
        factors."""
        scale = self._factorization.scale
        return float(scale[0]) if self._single else scale.copy()

    @property
    def residual(self) -> F64 | float:
        """``||P - scale * three2two @ C||_F / ||P||_F``; ndarray, shape (N,), or float; NaN
        without factors; 0 for :meth:`from_params`."""
        res = self._factorization.residual
        return float(res[0]) if self._single else res.copy()

    @property
    def ok(self) -> NDArray[np.bool_] | bool:
        """Whether each camera has factors; ndarray of bool, shape (N,), or bool."""
        ok = self._factorization.ok
        return bool(ok[0]) if self._single else ok

    @property
    def error(self) -> tuple[str | None, ...] | str | None:
        """Why each camera has no factors (None where it has them); tuple of N, or one."""
        err = self._factorization.error
        return err[0] if self._single else err

    @property
    def mirror(self) -> Mirror:
        """Mirror plane of the reflection factor the factors were computed with."""
        return self._factorization.mirror

    @property
    def f_sign(self) -> FSign:
        """Sign of the oriented focal length f of pinhole cameras."""
        return self._factorization.f_sign

    # -------------------------------------------------------------- what they make

    def as_matrix(self) -> F64:
        """The cameras rebuilt from their factors, ``scale * three2two @ C``.

        Returns
        -------
        ndarray, shape (N, 3, 4) or (3, 4)
            NaN for cameras without factors. For :func:`factorize` equal to its input to
            the ``residual``, about 1e-16 relative.

        References
        ----------
        (2.3), (2.11), (2.18).
        """
        factorization = self._factorization
        out = np.full((len(factorization), 3, 4), np.nan)
        for kind, idx, vals in _by_class(factorization):
            out[idx] = rebuild(kind, vals, factorization.scale[idx], perm=factorization.perm[idx],
                               mirror=factorization.mirror)
        out_: F64 = self._out(out)
        return out_

    def compose(self) -> Composition:
        """The products of the LC factors: ``three2two``, ``two2three``, normal and centre.

        Returns
        -------
        Composition
            ``camera`` (N, 3, 4) = ``three2two @ C``; ``three2two`` (N, 3, 4), the left 2D
            factors; ``two2three`` (N, 4, 3), which lifts a pixel ``(u, v, 1)`` onto the
            image plane; ``normal`` (N, 3), the plane's unit normal (the projection
            direction of parallel cameras); ``centre`` (N, 3), NaN for parallel cameras.
            Without the leading N for a single camera; NaN for cameras without factors.

        References
        ----------
        (2.3), (2.11), (2.18), (3.7), (3.8).
        """
        factorization = self._factorization
        n = len(factorization)
        parts = {"camera": np.full((n, 3, 4), np.nan), "three2two": np.full((n, 3, 4), np.nan),
                 "two2three": np.full((n, 4, 3), np.nan), "normal": np.full((n, 3), np.nan),
                 "centre": np.full((n, 3), np.nan)}
        for kind, idx, vals in _by_class(factorization):
            comp = compose(kind, vals, perm=factorization.perm[idx], mirror=factorization.mirror)
            for name, arr in parts.items():
                arr[idx] = getattr(comp, name)
        return Composition(**{k: self._out(v) for k, v in parts.items()})

    def krt(self) -> KRt:
        """``P = scale * K @ [R | t]`` of pinhole cameras, from their LC factors.

        Returns
        -------
        KRt
            ``K`` (N, 3, 3), upper triangular with a positive diagonal and ``K[2, 2] = 1``;
            ``R`` (N, 3, 3), a rotation (``det R = +1``); ``t`` (N, 3); ``centre`` (N, 3)
            ``= -R.T @ t``; ``scale`` (N,), of either sign. Without the leading N for a
            single camera. All NaN for cameras that are not pinhole or have no factors
            (affine and general cameras have no centre to put in ``[R | t]``); nothing is
            raised for them.

        References
        ----------
        docs/conventions.md §5.
        """
        factorization = self._factorization
        n = len(factorization)
        k, rot = np.full((n, 3, 3), np.nan), np.full((n, 3, 3), np.nan)
        t, centre, scale = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full(n, np.nan)
        for kind, idx, vals in _by_class(factorization):
            if kind == "pinhole":
                lc = from_lc(vals, factorization.scale[idx], factorization.mirror)
                k[idx], rot[idx], t[idx], centre[idx], scale[idx] = (
                    lc.K, lc.R, lc.t, lc.centre, lc.scale)
        return KRt(*(self._out(a) for a in (k, rot, t, centre, scale)))

    def to_json(
        self,
        scene: Scene | None = None,
        *,
        names: Sequence[str] | None = None,
        matrices: bool = False,
        krt: bool = False,
    ) -> str:
        """The ``lcfact.factors/2`` JSON document, as ``lcfact factorize`` writes it: one entry
        per image (``images[]``, each with its LC ``class``).

        Parameters
        ----------
        scene : Scene, optional
            The scene the cameras came from: its names, path and format go into the
            document, which is then byte-identical to ``lcfact factorize`` on that input.
            Without it the cameras are named ``cam0``, ``cam1``, ... and ``input`` is
            ``{"path": null, "format": "camlist"}`` (matrices, like a camera list).
        names : sequence of str, optional
            One name per camera, instead of the scene's or the default ones.
        matrices : bool
            Add every factor matrix, ``three2two`` and ``two2three`` (``--matrices``).
        krt : bool
            Add K, R, t, the centre and the scale of pinhole cameras and their difference to
            an RQ decomposition (``--krt``).

        Returns
        -------
        str
            Sorted keys, shortest round-trip floats, ``null`` for NaN, a final newline;
            ``lcfact.read`` reads it back (format ``factors``).
        """
        from lcfact.io.jsonio import dumps
        from lcfact.reports.factors import factors_document

        n = len(self._factorization)
        if scene is not None and len(scene.cameras) != n:
            raise ValueError(f"Expected `scene` to have {n} camera(s), got "
                             f"{len(scene.cameras)}")
        if names is None:
            names = scene.names if scene is not None else [f"cam{i}" for i in range(n)]
        if len(names) != n:
            raise ValueError(f"Expected `names` to have {counted(n, 'entry', 'entries')}, "
                             f"got {len(names)}")
        doc_scene = Scene(cameras=self._cameras, names=tuple(str(s) for s in names),
                          format=scene.format if scene is not None else "camlist",
                          path=scene.path if scene is not None else "")
        doc = factors_document(doc_scene, self._factorization, matrices=matrices, krt=krt)
        if scene is None:
            doc["input"]["path"] = None
        return dumps(doc)

    # -------------------------------------------------------------------- the inverse

    @classmethod
    def from_params(
        cls,
        kind: str | ArrayLike,
        params: Mapping[str, ArrayLike],
        scale: ArrayLike = 1.0,
        *,
        c: ArrayLike | None = None,
        perm: ArrayLike | None = None,
        mirror: Mirror | str = Mirror.PLUS,
        f_sign: FSign | str = FSign.NEGATIVE,
    ) -> Factors:
        """Cameras from their LC parameters: the inverse of :func:`factorize`.

        Parameters
        ----------
        kind : {"pinhole", "affine", "general"} or array_like of str, shape (N,)
            The class of every camera, or of each.
        params : mapping of str to array_like, shape () or (N,)
            The parameters of the classes in ``kind`` (``lcfact.PARAM_NAMES``); names among
            :data:`PARAMETERS`. A camera's entries for names its class does not have are
            ignored (may be NaN), so ``f.params`` of a mixed stack can be passed back.
        scale : array_like, shape () or (N,)
            ``P = scale * three2two @ C``; finite, non-zero.
        c : array_like, shape () or (N,), optional
            n_z (``f.derived["c"]``). Default ``sqrt((1 - r) * (1 + r))``, which loses
            digits as r approaches 1; pass it for a round trip to the last bit.
        perm : array_like of int, shape () or (N,), optional
            Row permutation (0, 1 or 2), required if there are general cameras.
        mirror : Mirror or {"plus", "minus"}
        f_sign : FSign or {"negative", "positive"}
            Must agree with the sign of every pinhole camera's ``f``.

        Returns
        -------
        Factors
            Single if ``kind`` and every array are scalars, else a stack of N; ``ok``
            everywhere, ``residual`` 0; ``as_matrix()`` gives the cameras.

        Raises
        ------
        ValueError
            For shapes other than () or (N,), an unknown or missing name, a class without
            factors (``invalid``), or a parameter out of its range (non-finite; f, sigma
            or rho zero; f of the wrong sign; r outside [0, 1]; c < 0; perm not 0, 1, 2).

        Examples
        --------
        >>> g = Factors.from_params(f.kind, f.params, f.scale, c=f.derived["c"],
        ...                         perm=f.perm, mirror=f.mirror, f_sign=f.f_sign)
        >>> np.array_equal(g.as_matrix(), f.as_matrix())
        True
        """
        mirror, f_sign = Mirror(mirror), FSign(f_sign)
        unknown = [k for k in params if k not in PARAMETERS]
        if unknown:
            raise ValueError(f"Unknown parameter(s) {', '.join(map(repr, unknown))}; expected "
                             f"names among {', '.join(PARAMETERS)}")
        given: dict[str, NDArray[Any]] = {"kind": np.asarray(kind, dtype=str)}
        given.update({f"params[{k!r}]": _float_array(f"params[{k!r}]", v)
                      for k, v in params.items()})
        given["scale"] = _float_array("scale", scale)
        if c is not None:
            given["c"] = _float_array("c", c)
        if perm is not None:
            given["perm"] = np.asarray(perm)
        for name, a in given.items():
            if a.ndim > 1:
                raise ValueError(f"Expected `{name}` to have shape () or (N,), got {a.shape}")
        lengths = {len(a) for a in given.values() if a.ndim == 1}
        if len(lengths) > 1:
            raise ValueError("Expected every array of shape (N,) to have the same N, got "
                             + ", ".join(f"`{k}` {a.shape}" for k, a in given.items()
                                         if a.ndim == 1))
        single = not lengths
        n = lengths.pop() if lengths else 1
        arr = {k: np.broadcast_to(a, (n,)) for k, a in given.items()}
        kinds = np.array(arr["kind"], dtype="<U7")
        bad = [str(k) for k in dict.fromkeys(kinds.tolist()) if k not in CLASSES]
        if bad:
            raise ValueError(f"Expected `kind` to be pinhole, affine or general, got "
                             f"{bad[0]!r}")
        values = {k: np.full(n, np.nan) for k in VALUE_NAMES}
        perm_out = np.full(n, -1, dtype=np.int64)
        scale_out = np.array(arr["scale"], dtype=np.float64)
        _check("scale", scale_out, np.isfinite(scale_out) & (scale_out != 0),
               "finite and non-zero")
        cameras = np.full((n, 3, 4), np.nan)
        in_front = np.full(n, -1, dtype=np.int8)
        for name in CLASSES:
            idx = np.flatnonzero(kinds == name)
            if not len(idx):
                continue
            missing = [k for k in PARAM_NAMES[name] if f"params[{k!r}]" not in arr]
            if missing:
                raise ValueError(f"`params` of {name} cameras: missing "
                                 f"{', '.join(missing)}")
            vals = {k: np.array(arr[f"params[{k!r}]"][idx]) for k in PARAM_NAMES[name]}
            for k, v in vals.items():
                _check(f"params[{k!r}]", v, np.isfinite(v), f"finite for {name} cameras", idx)
            r = vals["r"]
            _check("params['r']", r, (r >= 0) & (r <= 1), "in [0, 1]", idx)
            if c is None:
                vals["c"] = np.sqrt((1.0 - r) * (1.0 + r))
            else:
                vals["c"] = np.array(arr["c"][idx])
                _check("c", vals["c"], np.isfinite(vals["c"]) & (vals["c"] >= 0),
                       "finite and >= 0", idx)
            _check("params['sigma']", vals["sigma"], vals["sigma"] != 0, "non-zero", idx)
            if name == "pinhole":
                f = vals["f"]
                negative = f_sign is FSign.NEGATIVE
                _check("params['f']", f, f < 0 if negative else f > 0,
                       f"{'negative' if negative else 'positive'} (f_sign={f_sign.value!r})",
                       idx)
            else:
                _check("params['rho']", vals["rho"], vals["rho"] != 0, "non-zero", idx)
            sub_perm = None
            if name == "general":
                if "perm" not in arr:
                    raise ValueError("general cameras need `perm` (0, 1 or 2)")
                sub_perm = np.array(arr["perm"][idx])
                _check("perm", sub_perm, np.isin(sub_perm, (0, 1, 2)), "0, 1 or 2", idx)
                sub_perm = sub_perm.astype(np.int64)
                perm_out[idx] = sub_perm
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                extra = derived(name, vals, mirror=mirror)
                cameras[idx] = rebuild(name, vals, scale_out[idx], perm=sub_perm,
                                       mirror=mirror)
            for k, v in {**vals, **extra}.items():
                values[k][idx] = v
            if name == "pinhole":
                # The image plane is on the scene side iff f * sign(det Mn) < 0
                # (docs/conventions.md §2.2), i.e. iff det(three2two @ C)[:, :3] > 0.
                in_front[idx] = np.linalg.det(cameras[idx, :, :3] / scale_out[idx, None,
                                                                              None]) > 0
        factorization = Factorization(kind=kinds, values=values, perm=perm_out, scale=scale_out,
                             residual=np.zeros(n), in_front=in_front, error=(None,) * n,
                             mirror=mirror, f_sign=f_sign)
        return cls(factorization, cameras, single)


def _float_array(name: str, value: ArrayLike) -> F64:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"Expected `{name}` to be numbers, got {value!r}") from None


def _check(name: str, a: NDArray[Any], good: NDArray[np.bool_], what: str,
           idx: I64 | None = None) -> None:
    """Raise ValueError naming the first camera where ``good`` is False."""
    if not good.all():
        j = int(np.argmin(good))
        i = j if idx is None else int(idx[j])
        raise ValueError(f"Expected `{name}` to be {what}, got {a[j]!r} for camera {i}")


# ---------------------------------------------------------------------------- pipeline


def factorize(
    P: ArrayLike,
    *,
    mirror: Mirror | str = Mirror.PLUS,
    f_sign: FSign | str = FSign.NEGATIVE,
    jit: bool | None = None,
) -> Factors:
    """LC-factorize one camera or a stack of cameras.

    Parameters
    ----------
    P : array_like, shape (3, 4) or (N, 3, 4)
        Camera matrices. More leading dimensions are flattened: ``(2, 5, 3, 4)`` gives a
        stack of 10.
    mirror : Mirror or {"plus", "minus"}
        Mirror plane of the reflection factor: ``pi + xoy`` (default, defined for every
        camera) or ``pi - xoy`` (refused, per camera, for pinhole cameras whose image plane
        is parallel to xoy and not through the origin).
    f_sign : FSign or {"negative", "positive"}
        Sign of the oriented focal length of pinhole cameras (the paper's default:
        negative).
    jit : bool, optional
        Use the compiled kernel (numba); default: where the batch pays for it.
        Both paths give the same numbers within roundoff.

    Returns
    -------
    Factors
        Single for a ``(3, 4)`` input, else a stack of N. Cameras that are not cameras
        (rank < 3, non-finite entries) or that the mirror refuses are kept, with ``ok``
        False and the reason in ``error``; nothing is raised for them.

    Raises
    ------
    ValueError
        "Expected `P` to have shape (3, 4) or (N, 3, 4), got (4, 4)".

    References
    ----------
    (2.3), (2.4), (2.11), (2.18); docs/conventions.md §2-§4.

    Examples
    --------
    >>> f = lcfact.factorize(P)                 # P: (3, 4)
    >>> f.kind, f.params["f"], f.scale          # str, float, float
    >>> np.allclose(f.as_matrix(), P)
    True
    """
    try:
        p = np.asarray(P, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"Expected `P` to be an array of numbers, got {type(P).__name__}"
                         ) from None
    if p.ndim < 2 or p.shape[-2:] != (3, 4):
        raise ValueError(f"Expected `P` to have shape (3, 4) or (N, 3, 4), got {p.shape}")
    stack = p.reshape(-1, 3, 4)
    if len(stack):
        factorization = _factorize(stack, mirror=mirror, f_sign=f_sign, jit=jit)
    else:  # nothing to factorize (the numpy path wants one camera at least)
        factorization = _take(_factorize(np.eye(3, 4), mirror=mirror, f_sign=f_sign, jit=False),
                     np.zeros(0, dtype=np.int64))
    return Factors(factorization, stack, p.ndim == 2)


def _factorization_of(scene: Scene, factors: Factors | Factorization) -> Factorization:
    factorization = factors.factorization if isinstance(factors, Factors) else factors
    if len(factorization) != len(scene.cameras):
        raise ValueError(f"Expected `factors` to hold one camera per view of `scene` "
                         f"({len(scene.cameras)}), got {len(factorization)}")
    return factorization


def triangulate(
    scene: Scene,
    factors: Factors | Factorization,
    *,
    refine: bool = False,
    jit: bool | None = None,
) -> Triangulation:
    """Re-triangulate every point of ``scene`` from its track and the LC factors of its
    images' projections.

    Each observation's projection line comes from its image's factors (through the centre
    for pinhole projections, along the projection direction for parallel ones); the lines of
    a point's track meet in their symmedian point (the least-squares point), optionally
    refined.

    Parameters
    ----------
    scene : Scene
        From :func:`read`.
    factors : Factors or Factorization
        ``factorize(scene.cameras)``, one projection per image; images without factors give
        no lines.
    refine : bool
        Also refine each point (Levenberg-Marquardt, cameras fixed, through the full camera
        model, distortion included); a step is kept only if it lowers the point's error.
    jit : bool, optional
        Use the compiled kernels where they apply; default: where they pay.

    Returns
    -------
    Triangulation
        ``xyz`` (T, 3), ``status`` (T,), ``views`` (T,), ``error`` (M,) px per observation
        (``original_error`` (M,) of the input's points if it has any), ``refined`` (its
        ``xyz`` (T, 3)) and ``refined_error`` (M,) when refined, ``final_xyz`` (T, 3).

    Raises
    ------
    ValueError
        If ``factors`` does not hold one projection per image of ``scene``.

    References
    ----------
    (3.4), (3.7), (3.8).
    """
    return _triangulate(scene, _factorization_of(scene, factors), refine=refine, jit=jit)


def report(
    scene: Scene,
    factors: Factors | Factorization,
    triangulation: Triangulation,
    *,
    per_image: bool = False,
    worst: int = 0,
) -> Report:
    """The triangulation report: counts, statuses, reprojection statistics, displacement.

    Parameters
    ----------
    scene : Scene
    factors : Factors or Factorization
        One projection per image of ``scene``.
    triangulation : Triangulation
        ``triangulate(scene, factors, ...)``.
    per_image : bool
        Add the statistics of each image.
    worst : int
        List the ``worst`` points with the largest RMS error over their tracks.

    Returns
    -------
    Report
        What ``lcfact triangulate --json`` writes (schema ``lcfact.triangulation/2``).
    """
    return build_report(scene, _factorization_of(scene, factors), triangulation,
                        per_image=per_image, worst=worst)
