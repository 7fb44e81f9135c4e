"""The ``lcfact`` command line: wires readers, factorization, triangulation and reports.

Exit status: 0 success; 1 some images' projections invalid or a CI gate failed; 2 unusable
input or usage error (then nothing is written). Errors are one ``Error: ...`` line on stderr.
stdout gets the tables on a terminal and the JSON elsewhere (``--json``, ``--table`` choose).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, TypeVar

import click

from lcfact import __version__
from lcfact.conventions import INPUT_FORMATS
from lcfact.errors import InputError, LcfactError, UsageError
from lcfact.progress import Quiet, Step, shown
from lcfact.words import counted

if TYPE_CHECKING:
    from lcfact.io.colmap.parse import ColmapModel
    from lcfact.kernels.filtering import Filtered
    from lcfact.kernels.robust import Consensus
    from lcfact.kernels.triangulate import Triangulation
    from lcfact.reports.render import Steps
    from lcfact.scene import Scene, Source

F = TypeVar("F", bound=Callable[..., Any])


class _Group(click.Group):
    """Maps every :class:`LcfactError` to ``Error: ...`` and exit status 2, and an
    interrupt (Ctrl-C) to ``Aborted!`` and 130, as a shell reports a command stopped by
    SIGINT (click's own 1 is a failed gate's status), in one place."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            click.echo(err=True)  # closes the terminal's ^C
            click.echo("Aborted!", err=True)
            ctx.exit(130)
        except LcfactError as exc:
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(2)
        except OSError as exc:  # a file the system refuses to open, create or rename
            where = f"{exc.filename}: " if exc.filename else ""
            click.echo(f"Error: {where}{exc.strerror or exc}", err=True)
            ctx.exit(2)
        finally:
            dispatch = sys.modules.get("lcfact.kernels.dispatch")
            if dispatch is not None and dispatch.broken() is not None:
                click.echo(f"Warning: the compiled kernels do not load ({dispatch.broken()}); "
                           "every step ran in numpy", err=True)


def _input_options(func: F) -> F:
    func = click.option(
        "--format", "fmt", type=click.Choice(INPUT_FORMATS, case_sensitive=False), default=None,
        help="Input format (default: detected).",
    )(func)
    return click.argument("input", metavar="INPUT")(func)


def _output_options() -> Callable[[F], F]:
    """``--json``, ``--table`` and ``--report FILE``: the same in every command.

    On a terminal the tables are the default, elsewhere (a pipe, a file) the JSON."""
    def apply(func: F) -> F:
        func = click.option("--report", "report_file", type=click.Path(), default=None,
                            metavar="FILE", help="Also write the JSON report to FILE.")(func)
        func = click.option("--table", is_flag=True, help="Print the tables for people "
                            "(the default on a terminal).")(func)
        return click.option("--json", "as_json", is_flag=True, help="Print JSON to stdout "
                            "(the default when stdout is not a terminal).")(func)
    return apply


def _tables(as_json: bool, table: bool) -> bool:
    """Whether stdout gets the tables (else the JSON): ``--table``, ``--json``, or the tables
    on a terminal and JSON elsewhere."""
    if as_json and table:
        raise UsageError("--json and --table: give one of them")
    return table or (not as_json and sys.stdout.isatty())


def _print_tables(renderable: Any) -> None:
    from lcfact.reports.render import console

    console().print(renderable)


def _deliver(doc: dict[str, Any], report_file: str | None, tables: bool, render: str,
             *args: Any) -> None:
    """A command's JSON document to ``--report FILE`` (atomically), and to stdout as the
    tables ``reports.render.<render>(*args)`` draws (rich loaded only then) or as the JSON."""
    from lcfact.io.jsonio import dumps, write_text_atomic

    if report_file is not None:
        write_text_atomic(report_file, dumps(doc))
    if tables:
        from lcfact.reports import render as drawing

        _print_tables(getattr(drawing, render)(*args))
    else:
        click.echo(dumps(doc), nl=False)


def _plot_option(what: str) -> Callable[[F], F]:
    """``--plot FILE``, shared by the commands that draw."""
    return click.option("--plot", type=click.Path(), default=None,
                        callback=_check_plot,
                        help=f"Draw {what} to FILE (.png, .svg, .pdf; needs lcfact[plot]).")


def _filter_options(defaults: bool) -> Callable[[F], F]:
    """COLMAP's ``point_filtering`` thresholds, shared by ``filter`` and ``triangulate``."""
    def tail(what: str, default: str) -> str:
        return f" (default {default})." if defaults else (
            f"; any of the three filters what --output writes, the others at COLMAP's "
            f"defaults ({default} here).")

    def apply(func: F) -> F:
        func = click.option(
            "--min-track-length", type=click.IntRange(min=0), default=2 if defaults else None,
            metavar="N", help="Delete points with fewer than N observations"
            + tail("track", "2"))(func)
        func = click.option(
            "--min-tri-angle", type=float, default=1.5 if defaults else None,
            callback=_threshold, metavar="DEG",
            help="Delete points whose largest triangulation angle is below DEG degrees"
            + tail("angle", "1.5"))(func)
        return click.option(
            "--max-reproj-error", type=float, default=4.0 if defaults else None,
            callback=_threshold, metavar="PX",
            help="Unlink observations with a reprojection error above PX (or at negative "
            "depth)" + tail("error", "4"))(func)
    return apply


def _check_plot(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """Fail before any work when the figure cannot be written (extension, matplotlib)."""
    if value is not None:
        from lcfact.reports import plots

        plots.check(value)
    return value


def _threshold(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    """A threshold: a finite number >= 0, else a usage error before any work."""
    if value is None:
        return None
    if not (math.isfinite(value) and value >= 0):
        unit = "degrees" if param.metavar == "DEG" else "pixels"
        raise UsageError(f"{param.opts[0]} {value:g}: expected a finite number >= 0 ({unit})")
    return value + 0.0  # -0 is 0


def _guard(input: str, fmt: str | None, files: dict[str, str | None],
           folder: str | None = None, overwrite: bool = False, instead: str = "") -> None:
    """Refuse, before any work, outputs that would write over what the run reads, and a
    COLMAP model output from an input that is no COLMAP model (``instead``: what the command
    offers in its place)."""
    from lcfact.io import CONVERTED, detect, input_paths
    from lcfact.io.outputs import check_outputs

    writable = ("colmap", *(m.FORMAT for m in CONVERTED))
    if folder is not None and (fmt or detect(input)) not in writable:
        raise UsageError("--output writes a COLMAP model and needs an input with camera models "
                         "and poses (COLMAP, Bundler, NVM, OpenMVG, transforms.json)" + instead)
    check_outputs(*input_paths(input, fmt), files, ("--output", folder), overwrite=overwrite)


@contextmanager
def _steps() -> Iterator[Quiet | Steps]:
    """Progress on stderr where it is a terminal (rich's :class:`~lcfact.reports.render.Steps`,
    also told the notes of deep code: :func:`lcfact.progress.note`); elsewhere nothing,
    without loading rich."""
    if not sys.stderr.isatty():  # CI logs get no bars, whatever FORCE_COLOR says
        yield Quiet()
        return
    from lcfact.reports.render import Steps

    with Steps() as steps, shown(steps):
        yield steps


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="lcfact")
def cli() -> None:
    """LC factorization of images' 3x4 projections and symmedian-point triangulation.

    Reads COLMAP sparse models (binary or text), Oxford VGG multi-view files, Bundler
    bundle.out, VisualSfM NVM, OpenMVG sfm_data.json, instant-ngp / nerfstudio
    transforms.json, camera lists (3x4 matrices) and lcfact's own factors JSON.

    \b
    Exit status: 0 ok, 1 some images' projections invalid or a gate failed, 2 bad input or
    usage, 130 interrupted (Ctrl-C). Every command prints tables on a terminal and JSON
    elsewhere (--json, --table).
    """


@cli.command()
@_input_options
@click.option("-o", "--output", type=click.Path(), default=None,
              help="Write the JSON to FILE (atomically); stdout then gets the tables on a "
              "terminal (or with --table), and the JSON only with --json.")
@click.option("--mirror", type=click.Choice(["plus", "minus"], case_sensitive=False),
              default="plus", show_default=True,
              help="Mirror plane of the reflection factor (pi +- xoy).")
@click.option("--f-sign", type=click.Choice(["negative", "positive"], case_sensitive=False),
              default="negative", show_default=True, help="Sign of the oriented focal length f.")
@click.option("--matrices", is_flag=True, help="Add every factor matrix, three2two and "
              "two2three.")
@click.option("--krt", is_flag=True, help="Add K, R, t and the centre (pinhole projections) "
              "and their difference to an RQ decomposition.")
@_output_options()
@_plot_option("the images' LC geometry")
def factorize(
    input: str,
    fmt: str | None,
    output: str | None,
    mirror: str,
    f_sign: str,
    matrices: bool,
    krt: bool,
    as_json: bool,
    table: bool,
    report_file: str | None,
    plot: str | None,
) -> None:
    """LC-factorize the 3x4 projection of every image of INPUT.

    \b
    Examples:
      lcfact factorize cameras.txt
      lcfact factorize fixtures/vgg-house --krt -o house.json
      lcfact factorize model/ --table
      cat cameras.txt | lcfact factorize - | jq '.images[].params.f'
      lcfact factorize fixtures/vgg-house --plot cameras.png
    """
    from lcfact.io import read_scene
    from lcfact.io.jsonio import dumps
    from lcfact.kernels.factorize import factorize as lc_factorize

    tables = _tables(as_json, table)
    _guard(input, fmt, {"-o": output, "--report": report_file, "--plot": plot})
    with _steps() as step:
        scene = read_scene(input, fmt, step)
        step("factorizing", len(scene.cameras))
        factorization = lc_factorize(scene.cameras, mirror=mirror, f_sign=f_sign)
        if plot is not None:
            from lcfact.reports import plots

            step("plotting")
            plots.plot_cameras(scene, factorization, plot)
        text = None
        if not tables or output is not None or as_json or report_file is not None:
            from lcfact.io.jsonio import write_text_atomic
            from lcfact.reports.factors import factors_document

            step("writing")
            text = dumps(factors_document(scene, factorization, matrices=matrices, krt=krt))
            if output is not None and output != "-":
                write_text_atomic(output, text)
            if report_file is not None:  # the factors JSON is also the command's report
                write_text_atomic(report_file, text)
    if tables:
        from lcfact.reports.render import factors_table

        _print_tables(factors_table(scene, factorization))
    elif text is not None and (as_json or output is None or output == "-"):
        click.echo(text, nl=False)
    if not factorization.ok.all():
        sys.exit(1)


@cli.command()
@_input_options
@click.option("--refine", is_flag=True, help="L2-refine every point (Levenberg-Marquardt, "
              "cameras fixed) starting from its symmedian point.")
@_output_options()
@click.option("--robust", is_flag=True, help="Find each point's largest consistent set of "
              "observations (within --max-reproj-error, default 4 px) and triangulate those "
              "only; outliers are reported and left out of --output. With --robust, "
              "--max-reproj-error is the inlier threshold only: the point filter runs when "
              "--min-tri-angle or --min-track-length is given.")
@click.option("--per-image", is_flag=True, help="Add a per-image breakdown.")
@click.option("--worst", type=click.IntRange(min=0), default=0, metavar="N",
              help="List the N points with the largest RMS error (see --worst-by).")
@click.option("--worst-by", type=click.Choice(["error", "angle"], case_sensitive=False),
              default="error", show_default=True,
              help="Rank --worst by largest RMS error or by smallest triangulation angle.")
@click.option("--points", "points_file", type=click.Path(), default=None,
              help="Write one row per point (point, status, lines, observations, error_px, "
              "angle_deg, outliers, outlier_elements, written) to FILE: CSV if it ends in "
              ".csv, else JSON lines.")
@click.option("--tracks", "tracks_file", type=click.Path(), default=None, hidden=True,
              help="The former name of --points (its rows keep the former column names "
              "track and views).")
@click.option("--max-mean-error", type=float, default=None, callback=_threshold,
              metavar="PX",
              help="Exit 1 if the mean reprojection error exceeds PX.")
@click.option("--max-rms-error", type=float, default=None, callback=_threshold,
              metavar="PX",
              help="Exit 1 if the RMS reprojection error exceeds PX.")
@click.option("--fail-if-worse", type=float, default=None, callback=_threshold,
              metavar="TOL",
              help="Exit 1 if the mean error exceeds the original points' by more than TOL px.")
@click.option("-o", "--output", "output_dir", type=click.Path(), default=None,
              help="Write a COLMAP model with the re-triangulated points to DIR (new, empty, "
              "or lcfact's own earlier output).")
@click.option("--overwrite", is_flag=True, help="Let --output replace a non-empty folder "
              "that lcfact did not write (it is replaced whole).")
@click.option("--output-type", type=click.Choice(["bin", "txt"], case_sensitive=False),
              default=None, help="Encoding of --output (default: the input's).")
@click.option("--ply", type=click.Path(), default=None,
              help="Write the points as a binary PLY file.")
@click.option("--p3d", type=click.Path(), default=None,
              help="Write the points as a VGG p3d file.")
@_filter_options(defaults=False)
@_plot_option("the reprojection errors")
def triangulate(
    input: str,
    fmt: str | None,
    refine: bool,
    as_json: bool,
    table: bool,
    report_file: str | None,
    robust: bool,
    per_image: bool,
    worst: int,
    worst_by: str,
    points_file: str | None,
    tracks_file: str | None,
    max_reproj_error: float | None,
    min_tri_angle: float | None,
    min_track_length: int | None,
    max_mean_error: float | None,
    max_rms_error: float | None,
    fail_if_worse: float | None,
    output_dir: str | None,
    overwrite: bool,
    output_type: str | None,
    ply: str | None,
    p3d: str | None,
    plot: str | None,
) -> None:
    """Re-triangulate every point from its track with symmedian points and report
    reprojection errors.

    Projection lines come from the LC factors of every image's projection (pinhole, affine
    and general rank-2 alike); errors are measured through the full camera model against the
    observed pixels, for the input's own points, the symmedian points and (--refine) refined
    points.

    \b
    Examples:
      lcfact triangulate fixtures/vgg-house
      lcfact triangulate model/ --refine --per-image --worst 10
      lcfact triangulate model/ | jq .reprojection.symmedian.mean
      lcfact triangulate model/ --max-mean-error 1.0       # a CI gate
      lcfact triangulate model/ --refine -o model_refined/ --ply points.ply
      lcfact triangulate fixtures/vgg-house --refine --plot residuals.png
    """
    from lcfact.geometry.angles import view_rays
    from lcfact.geometry.rays import view_geometry
    from lcfact.io import estimated_observations, read_scene
    from lcfact.io.colmap.convert import model_of
    from lcfact.io.converted import ConvertedSource
    from lcfact.kernels import preload
    from lcfact.kernels.factorize import factorize as lc_factorize
    from lcfact.kernels.filtering import Thresholds, filter_points
    from lcfact.kernels.robust import robust_triangulate
    from lcfact.kernels.triangulate import compiled_work, output_points
    from lcfact.kernels.triangulate import triangulate as run_triangulation
    from lcfact.reports.conversion import Conversion
    from lcfact.reports.filtering import FilterSummary
    from lcfact.reports.triangulation import Gates, RobustSummary, build_report, evaluate_gates

    tables = _tables(as_json, table)
    if tracks_file is not None:
        if points_file is not None:
            raise UsageError("--tracks is the former name of --points: give one of them")
        points_file = tracks_file
    _guard(input, fmt, {"--report": report_file, "--ply": ply, "--p3d": p3d, "--plot": plot,
                        "--points": points_file}, output_dir, overwrite, "; use --ply or --p3d")
    # --max-reproj-error is --robust's inlier threshold; without --robust it, and with it the
    # other two, switch on the point filter
    filtering = not (min_tri_angle is None and min_track_length is None
                     and (max_reproj_error is None or robust))
    defaults = Thresholds()
    thresholds = Thresholds(
        defaults.max_reproj_error if max_reproj_error is None else max_reproj_error,
        defaults.min_tri_angle if min_tri_angle is None else min_tri_angle,
        defaults.min_track_length if min_track_length is None else min_track_length)
    with _steps() as step:
        # where a large model's compiled steps (its reading included) will pay for the
        # compiled kernels, they load before it is read
        observations, text = estimated_observations(input, fmt)
        work = compiled_work(observations, refine=refine)
        preload.now({**work, "decimals": text} if text else work)
        scene = read_scene(input, fmt, step)
        if scene.num_observations == 0:
            from lcfact.io.vgg import without_tracks

            why = without_tracks(input) if scene.format == "vgg" else None
            raise LcfactError(f"{input}: no points to triangulate: " + (
                why or "the input has cameras and images only") +
                " (info and factorize work on it)")
        # what writes the COLMAP model back at the end and the colours (PLY) are kept
        # aside; the scene goes on without them. A model that changes (converted, robust,
        # filtered) is taken whole now, while the scene has its observations
        source = scene.source if output_dir is not None or ply is not None else None
        conversion = Conversion.of(scene.source)
        model = (model_of(scene) if output_dir is not None and (
            isinstance(source, ConvertedSource) or robust or filtering) else None)
        scene = replace(scene, source=None)
        # the scene before --robust keeps its inliers, where an edited model or the outliers
        # need it (else not kept: its observed pixels are freed once every error is known)
        whole = scene if robust or model is not None else None
        step("factorizing", len(scene.cameras))
        factorization = lc_factorize(scene.cameras)
        consensus = None
        if robust:
            scene, triangulation, consensus = robust_triangulate(
                scene, factorization, thresholds.max_reproj_error, refine=refine, step=step)
        else:
            triangulation = run_triangulation(scene, factorization, refine=refine, step=step)
        filtered = None
        if filtering:
            step("filtering the points written")
            xyz, _ = output_points(scene, triangulation)
            filtered = filter_points(scene, xyz, thresholds, *view_rays(
                scene.cam_from_world, view_geometry(factorization)))
        if plot is None:  # every error is computed: the observed pixels are spent
            scene = replace(scene, obs_xy=scene.obs_xy[:0].copy())
        step("reporting")
        report = build_report(scene, factorization, triangulation, per_image=per_image,
                              worst=worst, worst_by=worst_by, conversion=conversion,
                              robust=None if consensus is None
                              else RobustSummary.of(scene if whole is None else whole,
                                                    consensus))
        if filtered is not None:
            report = replace(report, filter=FilterSummary.of(filtered, thresholds))
        gates = evaluate_gates(report, Gates(max_mean_error, max_rms_error, fail_if_worse),
                               triangulation.original_error)
        report = report.with_gates(gates)
        others = sum(f is not None for f in (ply, p3d, points_file))
        _write_points(scene, triangulation, source, output_dir, output_type, ply, p3d,
                      _Edits(model, whole, consensus, filtered), step, others)
        if points_file is not None:
            from lcfact.reports.tracks import write_tracks

            write_tracks(points_file, scene, triangulation, scene if whole is None else whole,
                         consensus, filtered, former=tracks_file is not None)
            step.advance()
        if plot is not None:
            from lcfact.reports import plots

            step("plotting")
            plots.plot_residuals(scene, triangulation, plot)
    _deliver(report.to_json(), report_file, tables, "report_tables", report)
    failed = [g for g in gates if not g.passed]
    for g in failed:
        click.echo(f"Gate failed: {g.reason}", err=True)
    if not factorization.ok.all():
        unfactored = counted(int((~factorization.ok).sum()), "image")
        click.echo(f"Warning: no LC factors for {unfactored}; their observations were not "
                   "used", err=True)
    if failed or not factorization.ok.all():
        sys.exit(1)


@dataclass(frozen=True)
class _Edits:
    """What changes the COLMAP model ``--output`` writes: the whole model (None: the input's
    own is written back with new points), the scene before ``--robust`` kept its inliers,
    the inliers found, and what the point filter kept."""

    model: ColmapModel | None
    whole: Scene | None
    consensus: Consensus | None
    filtered: Filtered | None


def _write_points(scene: Scene, triangulation: Triangulation, source: Source | None,
                  output_dir: str | None, output_type: str | None, ply: str | None,
                  p3d: str | None, edits: _Edits, step: Step, others: int) -> None:
    """The requested point outputs; untriangulated tracks keep the input's own point.
    ``step`` is told the files of the model as they are written, then the step "writing"
    of the ``others`` point files (PLY, p3d, and the --points file its caller writes) and
    each one written.

    A COLMAP input is written back from its ``source`` with new points; a converted,
    robust or filtered one as ``edits.model`` with its outliers, the points without
    consensus and what the filter removed taken out (binary unless ``--output-type txt`` or
    a text input)."""
    if output_dir is None and not others:  # nothing to write: no writer imported
        return
    import numpy as np

    from lcfact.io import points
    from lcfact.io.colmap import ColmapSource, write
    from lcfact.io.colmap.convert import kept_model
    from lcfact.io.converted import ConvertedSource
    from lcfact.kernels.triangulate import output_points

    xyz, errors = output_points(scene, triangulation)
    if output_dir is not None:
        binary = None if output_type is None else output_type == "bin"
        if edits.model is None:
            assert isinstance(source, ColmapSource)  # checked before reading
            write.write_points(source, scene.point_ids, xyz, errors, output_dir, binary=binary,
                               step=step)
        else:
            whole = edits.whole
            assert whole is not None  # kept with the model
            keep_obs = np.ones(whole.num_observations, dtype=bool)
            keep_point = np.ones(whole.num_tracks, dtype=bool)
            if edits.consensus is not None:
                keep_obs = edits.consensus.inlier.copy()
                keep_point &= ~edits.consensus.no_consensus
            if edits.filtered is not None:  # on the scene's (inlier) observations
                keep_obs[np.flatnonzero(keep_obs)] = edits.filtered.keep_observation
                keep_point &= edits.filtered.keep_point
                errors = np.where(edits.filtered.keep_point, edits.filtered.error, errors)
            model, track = kept_model(edits.model, whole, keep_obs, keep_point)
            if binary is None:
                binary = not isinstance(source, ColmapSource) or source.binary
            write.write_colmap(model, xyz[track], errors[track], output_dir, binary=binary,
                               step=step)
    if others:
        step("writing", others)
    if ply is not None:
        rgb = (source.point_rgb if isinstance(source, ColmapSource | ConvertedSource) else None)
        points.write_ply(ply, xyz, rgb)
        step.advance()
    if p3d is not None:
        points.write_p3d(p3d, xyz)
        step.advance()


@cli.command("filter")
@_input_options
@click.option("-o", "--output", "output_dir", type=click.Path(), required=True,
              help="Write the filtered COLMAP model to DIR (new, empty, or lcfact's own).")
@_filter_options(defaults=True)
@click.option("--overwrite", is_flag=True, help="Let --output replace a non-empty folder "
              "that lcfact did not write (it is replaced whole).")
@click.option("--output-type", type=click.Choice(["bin", "txt"], case_sensitive=False),
              default=None,
              help="Encoding of --output (default: the input's; bin for converted inputs).")
@_output_options()
def filter_model(input: str, fmt: str | None, output_dir: str, max_reproj_error: float,
                 min_tri_angle: float, min_track_length: int, overwrite: bool,
                 output_type: str | None, as_json: bool, table: bool,
                 report_file: str | None) -> None:
    """Clean a model's own points with COLMAP's point filtering, exactly.

    The rules and their order are COLMAP's (ObservationManager.FilterAllPoints3D, then
    FilterPoints3DWithShortTracks): observations with a reprojection error above
    --max-reproj-error (through the full camera model) or at negative depth are unlinked,
    and a point left with fewer than 2 is deleted; then points whose largest triangulation
    angle is below --min-tri-angle; then points with fewer than --min-track-length
    observations. Cameras, images, poses, keypoints, rigs and frames are kept; every removed
    observation's keypoint loses its point.

    \b
    Examples:
      lcfact filter model/ -o model_clean/
      lcfact filter model/ -o model_clean/ --max-reproj-error 2 --min-tri-angle 3
      lcfact filter bundle.out -o colmap_model/ | jq .removed
    """
    import numpy as np

    from lcfact.geometry.angles import view_rays
    from lcfact.io import read_scene
    from lcfact.io.colmap.convert import filtered_model, model_of, scene_order
    from lcfact.io.colmap.parse import ColmapSource
    from lcfact.io.colmap.write import write_colmap
    from lcfact.kernels.filtering import Thresholds, filter_points
    from lcfact.reports.conversion import Conversion
    from lcfact.reports.filtering import FilterReport, FilterSummary

    tables = _tables(as_json, table)
    _guard(input, fmt, {"--report": report_file}, output_dir, overwrite)
    thresholds = Thresholds(max_reproj_error, min_tri_angle, min_track_length)
    with _steps() as step:
        scene = read_scene(input, fmt, step)
        # cameras and images only (transforms.json): no point to filter, the model is
        # written as it is, as for a COLMAP model without points
        xyz = scene.points if scene.points is not None else np.zeros((scene.num_tracks, 3))
        step("filtering")
        centre, direction = view_rays(scene.cam_from_world)
        filtered = filter_points(scene, xyz, thresholds, centre, direction)
        model = model_of(scene)
        track, observation = scene_order(model, scene)
        keep_point = filtered.keep_point[track]
        kept = filtered_model(model, filtered.keep_observation[observation], keep_point)
        binary = (output_type == "bin" if output_type is not None
                  else not isinstance(scene.source, ColmapSource) or scene.source.binary)
        write_colmap(kept, kept.point_xyz, filtered.error[track][keep_point], output_dir,
                     binary=binary, step=step)
    report = FilterReport(scene.path, scene.format, str(output_dir),
                          FilterSummary.of(filtered, thresholds), Conversion.of(scene.source))
    _deliver(report.to_json(), report_file, tables, "filter_table", report.summary,
             f"lcfact filter {input} -> {output_dir}")


@cli.command()
@_input_options
@click.option("-o", "--output", "output_dir", type=click.Path(), required=True,
              help="Write the COLMAP model to DIR (new, empty, or lcfact's own).")
@click.option("--overwrite", is_flag=True, help="Let --output replace a non-empty folder "
              "that lcfact did not write (it is replaced whole).")
@click.option("--output-type", type=click.Choice(["bin", "txt"], case_sensitive=False),
              default=None,
              help="Encoding of --output (default: the input's; bin for converted inputs).")
@_output_options()
def convert(input: str, fmt: str | None, output_dir: str, overwrite: bool,
            output_type: str | None, as_json: bool, table: bool,
            report_file: str | None) -> None:
    """Write INPUT as a COLMAP model with its own points (nothing re-triangulated).

    Bundler, NVM and OpenMVG inputs become the COLMAP model that is exact for them; a
    transforms.json becomes cameras and images (no points); a COLMAP model is rewritten
    (e.g. in the other encoding). Each point's ERROR is its mean reprojection error through
    the camera model, as COLMAP computes it. What was written is printed as lcfact info
    prints it.

    \b
    Examples:
      lcfact convert bundle/bundle.out -o sparse/0
      lcfact convert transforms.json -o sparse/0
      lcfact convert model/ -o model_txt/ --output-type txt
    """
    import numpy as np

    from lcfact.io import read_scene
    from lcfact.io.colmap.convert import model_of
    from lcfact.io.colmap.parse import ColmapSource, to_scene
    from lcfact.io.colmap.write import write_colmap
    from lcfact.kernels.observations import reprojection_errors
    from lcfact.kernels.triangulate import track_mean
    from lcfact.reports.info import build_info

    tables = _tables(as_json, table)
    _guard(input, fmt, {"--report": report_file}, output_dir, overwrite)
    with _steps() as step:
        scene = read_scene(input, fmt, step)
        step("measuring the errors")
        model = model_of(scene)
        # the errors of the model as written: its rotations are unit quaternions (a file's
        # rotation written to 11 digits is one only to roundoff)
        written = to_scene(model, output_dir)
        errors = np.zeros(written.num_tracks)
        if written.points is not None and written.num_observations:
            errors = track_mean(written.obs_track, reprojection_errors(
                written, written.points, written.obs_xy)[0], written.num_tracks)
        binary = (output_type.lower() == "bin" if output_type is not None
                  else not isinstance(scene.source, ColmapSource) or scene.source.binary)
        write_colmap(model, model.point_xyz, errors, output_dir, binary=binary, step=step)
        found = build_info(read_scene(output_dir, "colmap", step))
    _deliver(found.to_json(), report_file, tables, "info_tables", found)


@cli.command()
@_input_options
@_output_options()
def info(input: str, fmt: str | None, as_json: bool, table: bool,
         report_file: str | None) -> None:
    """Show what INPUT holds, as colmap model_analyzer does, and more.

    Cameras (with and without images), rigs, frames, images, points, observations, mean
    track length, mean observations per image, mean reprojection error (the stored one, and
    whether it is current), the LC classes of the images, the track-length and
    observations-per-image histograms. A folder holding several COLMAP models (sparse/0,
    sparse/1, ...) lists each of them.

    \b
    Examples:
      lcfact info fixtures/colmap-hexgp/colmap_sparse
      lcfact info project/sparse            # every model under sparse/
      lcfact info fixtures/vgg-house --json | jq .track_lengths
    """
    from lcfact.io import read_scene
    from lcfact.io.colmap import SeveralModels
    from lcfact.reports.info import Info, ModelsInfo, UnreadableModel, build_info, models_info

    def model(folder: str) -> Info | UnreadableModel:
        try:
            return build_info(read_scene(folder, "colmap"))
        except InputError as exc:  # one damaged model does not hide the others
            return UnreadableModel(folder, str(exc))

    tables = _tables(as_json, table)
    if report_file is not None:
        try:
            _guard(input, fmt, {"--report": report_file})
        except SeveralModels as several:  # the report must not be written over any of them
            for d in several.models:
                try:
                    _guard(str(d), "colmap", {"--report": report_file})
                except InputError:  # a damaged model is listed as such, and read nothing
                    continue
    found: Info | ModelsInfo
    with _steps() as step:
        try:
            scene = read_scene(input, fmt, step)
            step("measuring the stored errors")
            found = build_info(scene)
        except SeveralModels as several:  # a parent of models: list each with its counts
            step("reading the models", len(several.models))
            models = []
            for d in several.models:
                models.append(model(str(d)))
                step.advance()
            found = models_info(input, models)
    _deliver(found.to_json(), report_file, tables, "info_tables", found)
    if isinstance(found, ModelsInfo) and any(isinstance(m, UnreadableModel)
                                             for m in found.models):
        sys.exit(1)  # listed with its error, but CI must see it


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point."""
    cli.main(args=list(argv) if argv is not None else None, prog_name="lcfact")
