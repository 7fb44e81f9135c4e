"""The malformed-input corpus: each file gets exactly its one-line error, exit 2, no output.

Cases live in ``tests/corpus/<case>/`` with their command, input, extra arguments (``args``,
optional) and expected ``Error:`` line in ``tests/corpus/cases*.json`` (one file per format
family); paths are relative to the repository root. Every file beside the input must be
byte-identical after the run.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import ROOT

from lcfact.cli import cli

CASES = {name: case for f in sorted((ROOT / "tests" / "corpus").glob("cases*.json"))
         for name, case in json.loads(f.read_text()).items()}


def test_corpus_is_large_enough():
    assert len(CASES) >= 40


@pytest.mark.parametrize("name", sorted(CASES))
def test_malformed_input(name, monkeypatch, tmp_path):
    case = CASES[name]
    monkeypatch.chdir(ROOT)
    out = tmp_path / "out.json"
    args = [case["command"], case["input"], *case.get("args", [])]
    if not {"-o", "--report"} & set(args):
        args += ["-o", str(out)] if case["command"] == "factorize" else ["--report", str(out)]
    before = _digest(Path(case["input"]).parent)
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2
    assert res.stdout == ""
    assert res.stderr == case["error"] + "\n"
    assert "Traceback" not in res.output
    assert not out.exists()
    assert _digest(Path(case["input"]).parent) == before  # the input is never touched


def _digest(folder: Path) -> dict[str, bytes]:
    """The bytes of every file under ``folder`` (nothing for a folder that is not there)."""
    return {str(p): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
