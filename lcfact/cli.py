"""The ``lcfact`` command line: wires readers, factorization, triangulation and reports.

Exit status: 0 success; 1 some cameras/tracks invalid or a CI gate failed; 2 unusable input or
usage error (then nothing is written). Errors are one ``Error: ...`` line on stderr.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import click
from rich.console import Console

from lcfact import __version__
from lcfact.errors import LcfactError
from lcfact.factorize import factorize as lc_factorize
from lcfact.jsonio import dumps, write_text_atomic
from lcfact.readers import FORMATS, read_scene

F = TypeVar("F", bound=Callable[..., Any])


class _Group(click.Group):
    """Maps every :class:`LcfactError` to ``Error: ...`` and exit status 2, in one place."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except LcfactError as exc:
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(2)


def _input_options(func: F) -> F:
    func = click.option(
        "--format", "fmt", type=click.Choice(FORMATS), default=None,
        help="Input format (default: detected).",
    )(func)
    return click.argument("input", metavar="INPUT")(func)


def _console() -> Console:
    """stdout console: the terminal's width, or 160 columns when piped (plain text)."""
    return Console(width=None if sys.stdout.isatty() else 160)


def _emit(text: str, output: str | None) -> None:
    """Write ``text`` to ``output`` atomically, or to stdout."""
    if output is None or output == "-":
        click.echo(text, nl=False)
    else:
        write_text_atomic(output, text)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="lcfact")
def cli() -> None:
    """LC factorization of linear cameras and symmedian-point triangulation.

    Reads COLMAP sparse models (binary or text), Oxford VGG multi-view files, camera lists
    (3x4 matrices) and lcfact's own factors JSON.

    \b
    Exit status: 0 ok, 1 some cameras/tracks invalid or a gate failed, 2 bad input or usage.
    """


@cli.command()
@_input_options
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Write the JSON to FILE (atomically) instead of stdout.")
@click.option("--mirror", type=click.Choice(["plus", "minus"]), default="plus",
              show_default=True, help="Mirror plane of the reflection factor (pi +- xoy).")
@click.option("--f-sign", type=click.Choice(["negative", "positive"]), default="negative",
              show_default=True, help="Sign of the oriented focal length f.")
@click.option("--matrices", is_flag=True, help="Add every factor matrix, three2two and "
              "two2three.")
@click.option("--krt", is_flag=True, help="Add K, R, t and the centre (pinhole cameras) "
              "and their difference to an RQ decomposition.")
@click.option("--table", is_flag=True, help="Print a table for people instead of JSON.")
def factorize(
    input: str,
    fmt: str | None,
    output: str | None,
    mirror: str,
    f_sign: str,
    matrices: bool,
    krt: bool,
    table: bool,
) -> None:
    """LC-factorize every camera of INPUT and write the parameters as JSON.

    \b
    Examples:
      lcfact factorize cams.txt
      lcfact factorize fixtures/vgg-house --krt -o house.json
      lcfact factorize model/ --table
      cat cams.txt | lcfact factorize - | jq '.cameras[].params.f'
    """
    scene = read_scene(input, fmt)
    fact = lc_factorize(scene.cameras, mirror=mirror, f_sign=f_sign)
    if table:
        from lcfact.tables import factors_table

        _console().print(factors_table(scene, fact))
    else:
        from lcfact.document import factors_document

        doc = factors_document(scene, fact, matrices=matrices, krt=krt)
        _emit(dumps(doc), output)
    if not fact.ok.all():
        sys.exit(1)


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point."""
    cli.main(args=list(argv) if argv is not None else None, prog_name="lcfact")
