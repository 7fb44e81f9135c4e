"""Regenerate the transcripts of the README's ``console`` blocks from the real ``lcfact``.

    .venv/bin/python tests/readme/regenerate.py            # rewrite README.md where it differs
    .venv/bin/python tests/readme/regenerate.py --check    # compare only: exit 1 on a difference

Every ```` ```console ```` block of README.md is a transcript: lines starting with ``$ `` are
commands, the lines after each (up to the next command or the end of the block) its output.
Each command runs through ``bash`` in a scratch folder holding a link to the repository's
``fixtures/`` (so that ``-o``/``--output`` write there, never into the repository), with the
venv's ``lcfact`` first on ``PATH``, ``COLUMNS`` columns, ``NO_COLOR`` (lcfact then writes no
escape sequence), stderr a pipe (no progress), and stdout a terminal (a pseudo-terminal of
:data:`COLUMNS` columns, so that a command prints what a user sees: the tables) unless the
command is a pipeline (then lcfact writes into a pipe, as it would for the user, and the
last command's output is captured). The output recorded is the
command's stderr, then its stdout, trailing white space stripped from every line. A
transcript is abbreviated only by the command itself (``| head -n 12``). Blocks of other
kinds (``sh``, ``text``, ``python``) are not run.
"""

from __future__ import annotations

import argparse
import difflib
import fcntl
import os
import pty
import re
import select
import shlex
import shutil
import struct
import subprocess
import sys
import tempfile
import termios
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent
README = ROOT / "README.md"
COLUMNS = 120
"""Terminal width of the transcripts."""
TIMEOUT = 300
"""Seconds one command may take."""

_BLOCK = re.compile(r"^```console\n(.*?)^```\n", re.S | re.M)


def commands(text: str) -> list[str]:
    """Every command of the README's console blocks, in order."""
    return [line[2:] for block in _BLOCK.finditer(text) for line in block.group(1).splitlines()
            if line.startswith("$ ")]


def _piped(command: str) -> bool:
    """Whether the shell pipes ``command``'s lcfact into another program: a ``|`` of the
    shell, not one quoted in a jq filter."""
    lexer = shlex.shlex(command, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    words = list(lexer)
    first = words.index("&&") if "&&" in words else len(words)  # lcfact comes first
    return "|" in words[:first]


def run(command: str, cwd: Path) -> str:
    """What ``command`` prints on a terminal (stderr first, then stdout), lines stripped."""
    path = [str(ROOT / ".venv" / "bin"), os.environ.get("PATH", "")]
    if shutil.which("jq") is None:  # the README pipes into jq: its stand-in (libjq, test extra)
        path.insert(1, str(Path(__file__).parent / "bin"))
    env = {**os.environ, "COLUMNS": str(COLUMNS), "NO_COLOR": "1", "TERM": "xterm",
           "PATH": os.pathsep.join(path)}
    env.pop("FORCE_COLOR", None)
    argv = ["bash", "-o", "pipefail", "-c", command]
    if _piped(command):  # lcfact writes into a pipe, and jq or head print uncoloured
        done = subprocess.run(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                              capture_output=True, timeout=TIMEOUT)
        return _lines(done.stderr + done.stdout)
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, COLUMNS, 0, 0))
    proc = subprocess.Popen(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=slave,
                            stderr=subprocess.PIPE)
    os.close(slave)
    out = bytearray()
    while True:  # drain the terminal while the command runs (it blocks on a full one)
        ready, _, _ = select.select([master], [], [], TIMEOUT)
        if not ready:
            proc.kill()
            raise RuntimeError(f"{command}: no output for {TIMEOUT} s")
        try:
            chunk = os.read(master, 65536)
        except OSError:  # the command closed the terminal
            break
        if not chunk:
            break
        out += chunk
    os.close(master)
    assert proc.stderr is not None
    err = proc.stderr.read()
    proc.wait(TIMEOUT)
    return _lines(err + bytes(out).replace(b"\r\n", b"\n"))


_SGR = re.compile(r"\x1b\[[0-9;]*m")
"""Colour escapes: jq before 1.7.1 colours a terminal whatever NO_COLOR says (lcfact's
own no-colour output is tested elsewhere)."""


def _lines(output: bytes) -> str:
    """``output`` as text without colour escapes, trailing white space stripped from every
    line and the end."""
    text = _SGR.sub("", output.decode())
    return "\n".join(line.rstrip() for line in text.rstrip().splitlines())


def regenerate(text: str) -> str:
    """The README with every console transcript replaced by the commands' real output."""
    with tempfile.TemporaryDirectory(prefix="lcfact-readme-") as scratch:
        cwd = Path(scratch)
        (cwd / "fixtures").symlink_to(ROOT / "fixtures")

        def block(match: re.Match[str]) -> str:
            lines = [f"$ {c}\n{run(c, cwd)}" for c in commands(match.group(0))]
            return "```console\n" + "\n".join(lines) + "\n```\n"

        out = _BLOCK.sub(block, text)
        for p in cwd.iterdir():  # what the commands wrote
            if p.name != "fixtures":
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="compare only; exit 1 if a transcript differs from the output")
    args = parser.parse_args(argv)
    text = README.read_text()
    new = regenerate(text)
    if new == text:
        print("README.md: transcripts current")
        return 0
    if args.check:
        sys.stdout.writelines(difflib.unified_diff(
            text.splitlines(True), new.splitlines(True), "README.md", "generated", n=1))
        print(f"README.md: transcripts differ; regenerate with python "
              f"{Path(__file__).relative_to(ROOT)}")
        return 1
    README.write_text(new)
    print("README.md: transcripts rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
