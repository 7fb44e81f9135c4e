"""The compiled kernels' loader (:mod:`lcfact.kernels.native`): argument specs, the arrays
passed, the chunks the threads run; the kernels' numbers are checked in test_jit.py."""

from __future__ import annotations

import numpy as np
import pytest

from lcfact.kernels import dispatch, native

needs_kernels = pytest.mark.skipif(not dispatch.AVAILABLE, reason="numba is not installed")


def test_specs_parse_and_bad_ones_are_refused():
    args = native.parse_spec("i8[:] f8[:,:]! f8 b1 u1[:]")
    assert [(a.code, a.ndim, a.out) for a in args] == [
        ("i8", 1, False), ("f8", 2, True), ("f8", 0, False), ("b1", 0, False), ("u1", 1, False)]
    for bad in ("f4[:]", "f8!", "u1", "f8[:]!!", "x"):
        with pytest.raises(ValueError, match="kernel argument"):
            native.parse_spec(bad)
    with pytest.raises(ValueError, match="returns nothing or i8"):
        native.kernel("f8[:]", returns="f8")


def test_helpers_run_only_inside_kernels():
    from lcfact.kernels import numba_symmedian

    with pytest.raises(TypeError, match="runs compiled only"):
        numba_symmedian._eig_extremes(1.0, 0.0, 0.0, 1.0, 0.0, 1.0)


@pytest.mark.parametrize("grain", [native.MIN_CHUNK, 128])
@pytest.mark.parametrize("n, threads", [(0, 2), (1, 2), ("2g-1", 2), ("2g", 2),
                                        (10**6 + 7, 2), (10**6, 1), (10**6, 64)])
def test_chunks_cover_the_range_in_order(monkeypatch, n, threads, grain):
    """Pieces of at least ``grain`` iterations ("2g": twice the grain)."""
    n = {"2g-1": 2 * grain - 1, "2g": 2 * grain}.get(n, n)
    monkeypatch.setattr(native, "workers", lambda: threads)
    chunks = native._chunks(n, grain)
    assert chunks[0][0] == 0 and chunks[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(chunks, chunks[1:], strict=False))
    assert all(b - a >= grain for a, b in chunks) or len(chunks) == 1
    assert len(chunks) == 1 if threads == 1 or n < 2 * grain else len(chunks) > 1


@needs_kernels
def test_arrays_are_checked_and_inputs_converted():
    """Inputs of another dtype or order are converted; an output must be passed as the
    kernel writes it (else the writes would go to a copy); shapes and counts are checked."""
    from lcfact.kernels import numba_camera_models as m

    view = np.zeros(3, dtype=np.int32)  # converted to int64
    code = np.zeros(1, dtype=np.int64)
    intr = np.zeros((1, 16))
    intr[0, :2] = 1.0
    xy = np.asfortranarray(np.arange(6.0).reshape(3, 2))  # converted to C order
    out = np.zeros((3, 2))
    m._undistort_kernel(3, view, code, intr, xy, out)  # PINHOLE: the pixels themselves
    np.testing.assert_array_equal(out, xy)
    with pytest.raises(TypeError, match="output array must be C-contiguous float64"):
        m._undistort_kernel(3, view, code, intr, xy, np.zeros((2, 3)).T)
    with pytest.raises(TypeError, match="expected a 2-D array"):
        m._undistort_kernel(3, view, code, intr, xy.ravel(), out)
    with pytest.raises(TypeError, match="takes 5 arguments after n"):
        m._undistort_kernel(3, view, code, intr, xy)


@needs_kernels
@pytest.mark.parametrize("threads", [1, 2, 7])
def test_results_do_not_depend_on_the_threads(monkeypatch, rng, threads):
    """A kernel's range split among threads gives what one call gives, bit for bit (each
    iteration writes its own items), and summed results add up."""
    from lcfact.kernels import numba_decimals

    monkeypatch.setattr(native, "workers", lambda: threads)
    lines = [" ".join(f"{x:.6g}" for x in rng.normal(size=int(k)))
             for k in rng.integers(1, 9, 3 * native.MIN_CHUNK)]
    lines[5] = " 1 2"  # a space first: one bad line
    lines[-1] = "1  2"  # two in a row: another
    data = np.frombuffer("\n".join(lines).encode(), dtype=np.uint8)
    breaks = np.flatnonzero(data == 10)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [len(data)]])
    counts = np.zeros(len(lines), dtype=np.int64)
    assert numba_decimals._counts(len(lines), data, starts, ends, counts) == 2
    ok = [i for i in range(len(lines)) if i not in (5, len(lines) - 1)]
    assert counts[ok].tolist() == [len(lines[i].split()) for i in ok]


@needs_kernels
def test_loop_bounds_and_read_only_outputs_are_refused():
    """The compiled code checks no bound: the loop's length must be its array's, and an
    output must be writable (a read-only buffer would be written through its pointer)."""
    from lcfact.kernels import numba_camera_models as m

    view, code, intr = np.zeros(3, dtype=np.int64), np.zeros(1, dtype=np.int64), np.ones((1, 16))
    xy, out = np.zeros((3, 2)), np.zeros((3, 2))
    with pytest.raises(ValueError, match="4 iterations over an argument of 3"):
        m._undistort_kernel(4, view, code, intr, xy, out)
    out.flags.writeable = False
    with pytest.raises(TypeError, match="output array is read-only"):
        m._undistort_kernel(3, view, code, intr, xy, out)
    with pytest.raises(ValueError, match="is a scalar"):
        native.kernel("f8 f8[:]")(lambda start, stop, x, y: None)


def test_the_cache_is_this_installs_own(tmp_path, monkeypatch):
    """Two clones or installs never share a build: the key names this package's folder, and
    a cache built from sources outside it is not loaded, even where they are unchanged."""
    assert str(native.PACKAGE) in native.cache_key()
    other = tmp_path / "lcfact" / "kernels" / "numba_symmedian.py"
    other.parent.mkdir(parents=True)
    other.write_bytes(b"# another tree's kernels\n")
    body = b"object code"
    index = {"key": native.cache_key(), "body": native.fingerprint(body), "kernels": {},
             "sources": {str(other): native.fingerprint(other.read_bytes())}}
    path = tmp_path / "kernels.bin"
    import json

    path.write_bytes(json.dumps(index).encode() + b"\n" + body)
    assert native.read_cache(path) is None
    mine = native.PACKAGE / "kernels" / "numba_symmedian.py"
    index["sources"] = {str(mine): native.fingerprint(mine.read_bytes())}
    path.write_bytes(json.dumps(index).encode() + b"\n" + body)
    assert native.read_cache(path) == (index, body)
    monkeypatch.setenv("NUMBA_OPT", "0")  # numba's settings change what it compiles
    native.cache_key.cache_clear()
    try:
        assert '"NUMBA_OPT": "0"' in native.cache_key()
        assert native.read_cache(path) is None
    finally:
        monkeypatch.delenv("NUMBA_OPT")
        native.cache_key.cache_clear()


@needs_kernels
def test_an_unwritable_cache_is_found_before_compiling(tmp_path, monkeypatch):
    """A cache folder that cannot be made or written: no minute of compiling for nothing,
    the steps run in numpy and say why; ``jit=True`` raises that reason, cleanly."""
    blocker = tmp_path / "a file"
    blocker.write_text("")
    monkeypatch.setenv("LCFACT_CACHE_DIR", str(blocker / "cache"))
    builds = []
    monkeypatch.setattr(native, "build", builds.append)
    monkeypatch.setattr(native, "_library", None)
    monkeypatch.setattr(native, "_broken", None)
    assert not native.usable() and builds == []
    assert "NotADirectoryError" in (native.broken() or "")
    assert not dispatch.use_compiled("refine", 10**8)
    with pytest.raises(RuntimeError, match="jit=True, but the compiled kernels do not load"):
        dispatch.use_compiled("refine", 10, jit=True)


@needs_kernels
def test_numba_in_the_same_process_keeps_its_own_runtime():
    """Loading the kernels binds numba's runtime functions only where nothing has: a numba
    used beside lcfact still raises its exceptions (instead of stopping the process)."""
    import subprocess
    import sys

    code = """
import numba, numpy as np, lcfact

@numba.njit
def fails(x):
    if x > 0:
        raise ValueError("numba's own exception")
    return x

fails(-1)
lcfact.factorize(np.random.rand(4, 3, 4), jit=True)  # loads lcfact's kernels
try:
    fails(1)
except ValueError as e:
    print(e)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "numba's own exception"
