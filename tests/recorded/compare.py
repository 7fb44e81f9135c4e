"""The JSON of ``factorize``, ``triangulate --refine`` and ``info`` on every fixture, recorded
from main before the package was restructured (``recorded-on.txt`` says how), and compared
byte for byte after it.

    .venv/bin/python tests/recorded/compare.py            # compare: exit 1 on any difference
    .venv/bin/python tests/recorded/compare.py --record   # record anew (only before a move)

A restructuring that changes no behaviour leaves every file byte-identical on the machine
that recorded them (``recorded-on.txt`` says which, and from which commit). On another CPU the
last digits of the floating-point results may differ (README, "Testing"), so this is a tool
for the machine that made the move, not a test of the suite.
"""

from __future__ import annotations

import argparse
import difflib
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent

FIXTURES = ("vgg-house", "vgg-rotdino-affine", "colmap-bartoszek", "colmap-bartoszek/dense/0",
            "colmap-hexgp/colmap_sparse", "colmap-hexgp/colmap_text")
COMMANDS = {
    "factorize": ("factorize", "--krt", "--matrices"),
    "triangulate": ("triangulate", "--refine", "--json", "--per-image", "--worst", "5"),
    "info": ("info", "--json"),
}


def outputs() -> dict[str, tuple[str, ...]]:
    """File name -> lcfact arguments, run from the repository root."""
    out = {}
    for fixture in FIXTURES:
        for name, (command, *options) in COMMANDS.items():
            out[f"{fixture.replace('/', '_')}.{name}.json"] = (command, f"fixtures/{fixture}",
                                                               *options)
    return out


def run(args: tuple[str, ...]) -> bytes:
    res = subprocess.run([sys.executable, "-m", "lcfact", *args], cwd=ROOT, capture_output=True)
    if res.returncode not in (0, 1):
        raise SystemExit(f"lcfact {' '.join(args)}: exit {res.returncode}: "
                         f"{res.stderr.decode()}")
    return res.stdout


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", action="store_true", help="write the outputs anew")
    args = parser.parse_args(argv)
    if args.record:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip()
        (HERE / "recorded-on.txt").write_text(
            f"commit {commit}\nmachine {platform.machine()} {platform.processor()}\n"
            f"python {platform.python_version()}\n")  # add how it was recorded, by hand
    failed = 0
    for name, lcfact_args in outputs().items():
        now = run(lcfact_args)
        path = HERE / name
        if args.record:
            path.write_bytes(now)
            continue
        before = path.read_bytes()
        if now != before:
            failed += 1
            diff = difflib.unified_diff(before.decode().splitlines(), now.decode().splitlines(),
                                        f"recorded/{name}", "now", lineterm="", n=1)
            print("\n".join(list(diff)[:40]))
    total = len(outputs())
    print(f"{total - failed} of {total} outputs byte-identical" if not args.record
          else f"recorded {total} outputs")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
