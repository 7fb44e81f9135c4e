"""Regenerate every golden file in this folder from the ``lcfact`` CLI on the bundled fixtures.

    .venv/bin/python tests/golden/regenerate.py            # rewrite the files that changed
    .venv/bin/python tests/golden/regenerate.py --check    # compare only: exit 1 on a difference

Each golden is exactly the standard output of one CLI command, run from the repository root
(the goldens record the input path relative to it, e.g. ``fixtures/vgg-house``). ``--check``
compares byte for byte. The factorization golden holds floating-point results whose last
digits depend on the CPU (numpy picks SIMD kernels at run time) and on numba; on another
machine compare it with ``--check --rtol 1e-9``: its numbers then agree to that relative
tolerance, and its round-off measures (``residual``, ``max_residual``, ``rq_difference``)
only need to stay below :data:`ROUND_OFF_BOUND`. The ``info`` goldens of the VGG fixtures hold
counts and values copied from the input files, which are the same on every machine: they are
always compared byte for byte; those of the COLMAP fixtures also hold the stored errors'
currency, measured by reprojecting the points, and compare like the factorization's.
``tests/test_golden.py`` runs the check, and checks each golden independently.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

GOLDEN = Path(__file__).resolve().parent
ROOT = GOLDEN.parent.parent

ROUND_OFF_KEYS = frozenset({"residual", "max_residual", "rq_difference"})
"""Keys whose values (or whose sub-values) are round-off sizes (~1e-16): bounded, not equal."""
ROUND_OFF_BOUND = 1e-12
"""The README's bound on a factorization's residual ||P - scale three2two C|| / ||P||."""

INFO_CASES = ("vgg-house", "vgg-rotdino-affine", "colmap-bartoszek", "colmap-bartoszek/dense/0",
              "colmap-hexgp/colmap_sparse", "colmap-hexgp/colmap_text")


@dataclass(frozen=True)
class Golden:
    name: str
    """File name in this folder."""
    args: tuple[str, ...]
    """``lcfact`` arguments that print it (run from the repository root)."""
    exact: bool
    """Byte-identical on every machine (no floating-point computation in it)."""


GOLDENS: tuple[Golden, ...] = (
    Golden("house_factors.json", ("factorize", "fixtures/vgg-house", "--krt"), exact=False),
    *(Golden(f"info_{case.replace('/', '_')}.json", ("info", f"fixtures/{case}", "--json"),
             exact=case.startswith("vgg")) for case in INFO_CASES),
)


@contextmanager
def _in_root() -> Iterator[None]:
    old = Path.cwd()
    os.chdir(ROOT)
    try:
        yield
    finally:
        os.chdir(old)


def render(golden: Golden) -> bytes:
    """The bytes the CLI prints for this golden now (in-process, from the repository root)."""
    from click.testing import CliRunner

    from lcfact.cli import cli

    try:  # click < 8.2 mixes stderr into stdout unless told not to; 8.2 keeps them apart
        runner = CliRunner(mix_stderr=False)  # type: ignore[call-arg]
    except TypeError:
        runner = CliRunner()
    with _in_root():
        res = runner.invoke(cli, list(golden.args), catch_exceptions=False)
    if res.exit_code != 0:
        raise RuntimeError(f"lcfact {' '.join(golden.args)}: exit {res.exit_code}: "
                           f"{res.stderr.strip()}")
    return res.stdout_bytes


TINY = 1e-6
"""Numbers smaller than this are compared to ``rtol * TINY`` absolutely: a value that is 0 on
one CPU may be 1e-17 on another."""


def _numbers_differ(a: float, b: float, rtol: float) -> bool:
    return not (math.isfinite(a) and math.isfinite(b)) or abs(a - b) > rtol * max(
        abs(a), abs(b), TINY)


def json_differences(expected: Any, actual: Any, rtol: float, path: str = "$",
                     round_off: bool = False) -> list[str]:
    """Where two JSON values differ: keys, lengths, strings, integers and booleans exactly;
    floats to ``rtol`` relative; round-off measures (:data:`ROUND_OFF_KEYS`) both at most
    :data:`ROUND_OFF_BOUND`."""
    out: list[str] = []
    if isinstance(expected, dict):
        if not isinstance(actual, dict) or set(expected) != set(actual):
            return [f"{path}: keys {sorted(expected)} != "
                    f"{sorted(actual) if isinstance(actual, dict) else actual!r}"]
        for k in expected:
            out += json_differences(expected[k], actual[k], rtol, f"{path}.{k}",
                                    round_off or k in ROUND_OFF_KEYS)
    elif isinstance(expected, list):
        if not isinstance(actual, list) or len(expected) != len(actual):
            return [f"{path}: {len(expected)} entries != "
                    f"{len(actual) if isinstance(actual, list) else actual!r}"]
        for i, (x, y) in enumerate(zip(expected, actual, strict=True)):
            out += json_differences(x, y, rtol, f"{path}[{i}]", round_off)
    elif isinstance(expected, float) and isinstance(actual, float):
        if round_off:
            if not (abs(expected) <= ROUND_OFF_BOUND and abs(actual) <= ROUND_OFF_BOUND):
                out.append(f"{path}: round-off {expected!r} / {actual!r} above "
                           f"{ROUND_OFF_BOUND:g}")
        elif _numbers_differ(expected, actual, rtol):
            out.append(f"{path}: {expected!r} != {actual!r}")
    elif type(expected) is not type(actual) or expected != actual:
        out.append(f"{path}: {expected!r} != {actual!r}")
    return out


def differences(golden: Golden, committed: bytes, current: bytes,
                rtol: float | None = None) -> list[str]:
    """Why ``current`` does not match the committed golden (empty when it does).

    Byte for byte, except for a golden that is not :attr:`Golden.exact` when ``rtol`` is
    given: then compared as JSON by :func:`json_differences`.
    """
    if committed == current:
        return []
    if rtol is not None and not golden.exact:
        return json_differences(json.loads(committed), json.loads(current), rtol)
    diff = difflib.unified_diff(committed.decode().splitlines(), current.decode().splitlines(),
                                f"committed/{golden.name}", f"current/{golden.name}",
                                lineterm="", n=1)
    return ["not byte-identical:", *list(diff)[:40]]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="compare only; exit 1 if a golden differs from the code's output")
    parser.add_argument("--rtol", type=float, default=None,
                        help="with --check: compare the floating-point goldens as JSON, "
                             "numbers to RTOL relative (for another CPU); default: bytes")
    args = parser.parse_args(argv)
    if args.rtol is not None and not args.check:
        parser.error("--rtol goes with --check")
    failed = 0
    for golden in GOLDENS:
        path = GOLDEN / golden.name
        current = render(golden)
        committed = path.read_bytes() if path.is_file() else b""
        problems = differences(golden, committed, current, args.rtol) if committed else [
            "missing"]
        if args.check:
            if problems:
                failed += 1
                print(f"{golden.name}: differs", *problems, sep="\n  ")
            else:
                print(f"{golden.name}: ok")
        elif committed != current:
            path.write_bytes(current)
            print(f"{golden.name}: rewritten")
        else:
            print(f"{golden.name}: unchanged")
    if failed:
        print(f"{failed} of {len(GOLDENS)} golden files differ; regenerate with "
              f"python {Path(__file__).relative_to(ROOT)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
