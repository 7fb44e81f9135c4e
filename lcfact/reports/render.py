"""Everything rich draws for people: the stdout console, the tables of the factors, of a
triangulation report and of ``lcfact info``, and the progress of a command's steps on stderr.

The only module that imports rich (JSON stays the machine interface). Tables are plain text
(no colour, 160 columns) when stdout is not a terminal or ``NO_COLOR`` is set; progress shows
only when stderr is a terminal.
"""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.console import Console, Group, RenderableType
from rich.table import Table

from lcfact.reports.info import Info, ModelsInfo, UnreadableModel
from lcfact.words import counted

if TYPE_CHECKING:
    from rich.progress import Progress, ProgressColumn, TaskID

    from lcfact.geometry.factorize import Factorization
    from lcfact.reports.filtering import FilterSummary
    from lcfact.reports.triangulation import Report
    from lcfact.scene import Scene


def console() -> Console:
    """stdout console: the terminal's width (or ``COLUMNS``), else 160 columns when piped;
    plain text (no escape sequence at all) when piped or ``NO_COLOR`` is set."""
    return Console(width=None if sys.stdout.isatty() or os.environ.get("COLUMNS") else 160,
                   color_system=None if os.environ.get("NO_COLOR") else "auto")


class Steps:
    """Progress on stderr, only when stderr is a terminal: one line per step with its elapsed
    time, cleared when the command ends. A step whose size is known (``total``: images,
    models, points, bytes read, ...) shows its count, a bar and the time left as it advances;
    the others a pulsing bar. A note is printed above the bars, and stays.

    Use as a context manager; calling it with a step's name (and its ``total``, if known)
    starts that step and ends the one before; :meth:`advance` counts the step's items done.
    """

    def __init__(self) -> None:
        from rich.progress import (
            BarColumn,
            Progress,
            SpinnerColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        stderr = Console(stderr=True)
        self.progress: Progress | None = Progress(
            SpinnerColumn(), TextColumn("lcfact: {task.description}"), BarColumn(),
            _count_column(), TimeElapsedColumn(), TimeRemainingColumn(),
            console=stderr, transient=True) if stderr.is_terminal else None
        self.task: TaskID | None = None

    def __enter__(self) -> Steps:
        if self.progress is not None:
            self.progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.__exit__(None, None, None)

    def __call__(self, name: str, total: int | None = None, unit: str = "") -> None:
        if self.progress is None:
            return
        if self.task is not None:  # the previous step is done: its bar fills, time stops
            done = self.progress.tasks[-1].total or 1
            self.progress.update(self.task, total=done, completed=done)
        self.task = self.progress.add_task(name, total=total, unit=unit,
                                           sized=total is not None)

    def advance(self, n: int = 1) -> None:
        """``n`` more items of the current step are done."""
        if self.progress is not None and self.task is not None:
            self.progress.advance(self.task, n)

    def note(self, text: str) -> None:
        """Print ``text`` (``lcfact: text``) above the bars."""
        if self.progress is not None:
            self.progress.console.print(f"lcfact: {text}", markup=False, highlight=False)


def _count_column() -> ProgressColumn:
    """The column "done/total" of a step of known size (MiB for a step in bytes)."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    from lcfact.progress import BYTES

    class Count(ProgressColumn):
        def render(self, task: Any) -> Text:
            """``done/total``; nothing for a step of unknown size (also once it ends)."""
            if task.total is None or not task.fields.get("sized", True):
                return Text("")
            if task.fields.get("unit") == BYTES:
                mib = 1 << 20
                return Text(f"{task.completed / mib:.1f}/{task.total / mib:.1f} MiB",
                            style="progress.download")
            return Text(f"{int(task.completed)}/{int(task.total)}",
                        style="progress.download")

    return Count()


def _table(title: str, **options: Any) -> Table:
    """A table at least as wide as its title, so that a title naming a path is never
    wrapped inside the path (only a terminal narrower than the title folds it)."""
    return Table(title=title, min_width=len(title), **options)


def _number(x: float | None, spec: str = ".4g") -> str:
    """``x`` formatted, or nothing for None."""
    return "" if x is None else format(x, spec)


def _finite(x: float, digits: int = 6) -> str:
    """``x`` to ``digits`` significant digits, or nothing if it is not finite."""
    return "" if not np.isfinite(x) else f"{x:.{digits}g}"


# ----------------------------------------------------------------------------- factorize


def factors_table(scene: Scene, factorization: Factorization) -> Table:
    """One row per image: LC class, main parameters, residual, status."""
    t = _table(f"LC factors of {scene.path} "
               f"({scene.format}, {counted(len(factorization), 'image')})")
    for column in ("image", "class", "f|rho", "sigma", "tau", "u, v", "alpha", "centre|dir",
                   "resid."):
        t.add_column(column, justify="left" if column in ("image", "class") else "right")
    values = factorization.values
    for i in range(len(factorization)):
        kind = str(factorization.kind[i])
        if factorization.error[i] is not None:
            t.add_row(scene.names[i], kind, f"[red]{factorization.error[i]}[/red]")
            continue
        if kind == "pinhole":
            first = _finite(values["f"][i], 5)
            where = " ".join(_finite(values[k][i], 4) for k in ("x_s", "y_s", "z_s"))
        else:
            first = _finite(values["rho"][i], 5)
            r, theta, c = values["r"][i], values["theta"][i], values["c"][i]
            where = " ".join(_finite(x, 3) for x in (r * np.cos(theta), r * np.sin(theta), c))
        t.add_row(
            scene.names[i], kind, first, _finite(values["sigma"][i], 4),
            _finite(values["tau"][i], 3),
            f"{_finite(values['u'][i], 4)}, {_finite(values['v'][i], 4)}",
            _finite(values["alpha"][i], 3), where, f"{factorization.residual[i]:.0e}",
        )
    return t


# ----------------------------------------------------------------------------- triangulate


def report_tables(report: Report) -> Group:
    """Rich tables of a report: counts, reprojection, displacement, per image, worst."""
    counts = report.counts
    parts: list[RenderableType] = []
    summary = _table(f"lcfact triangulate {report.path} ({report.format})", show_header=False)
    summary.add_row("cameras / images", f"{counts.cameras} / {counts.images}")
    summary.add_row("LC classes of the images",
                    ", ".join(f"{n} {k}" for k, n in counts.classes.items() if n))
    summary.add_row("points / observations", f"{counts.points} / {counts.observations}")
    summary.add_row("triangulated", f"{counts.triangulated} ({counts.skipped} skipped)")
    summary.add_row("status", ", ".join(f"{k} {n}" for k, n in counts.status.items()))
    if counts.observations_without_ray:
        summary.add_row("observations without a ray", str(counts.observations_without_ray))
    parts.append(summary)
    if report.conversion is not None:
        parts.extend(report.conversion.lines())
    reprojection = report.reprojection
    t = Table(title="reprojection error (px), observations of triangulated points")
    for column in ("points", "mean", "rms", "median", "p90", "p99", "max", "n", "COLMAP mean"):
        t.add_column(column, justify="left" if column == "points" else "right")
    for name, errors in reprojection.sets.items():
        s = errors.statistics
        t.add_row(name, *[_number(x) for x in (s.mean, s.rms, s.median, s.p90, s.p99, s.max)],
                  str(s.n), _number(errors.colmap_mean))
    parts.append(t)
    stored = reprojection.stored_error
    if stored is not None:
        parts.append(f"COLMAP's stored per-point errors: {stored.sentence()}")
    if report.displacement is not None:
        for name, d in report.displacement.items():
            if d.points and d.relative is not None:
                parts.append(f"displacement from the original points ({name}): median "
                             f"{_number(d.median)}, p90 {_number(d.p90)}, max "
                             f"{_number(d.max)} (max {_number(d.relative.max, '.2e')} of the "
                             "scene extent)")
    if report.robust is not None:
        r = report.robust
        parts.append(f"robust (--max-reproj-error {r.threshold:g} px): {r.outliers} of "
                     f"{counted(r.observations, 'observation')} are outliers, left out; "
                     f"{counted(r.no_consensus, 'point')} without consensus")
    if report.filter is not None:
        parts.append(filter_table(report.filter, "point filter (what --output writes)"))
    angles = report.angles
    if angles is not None and angles.points:
        parts.append(f"triangulation angles (deg): median {_number(angles.median)}, p10 "
                     f"{_number(angles.p10)}; "
                     + ", ".join(f"{share:.1%} below {lim:g}" for lim, share in angles.below))
    refinement = report.refinement
    if refinement is not None:
        line = (f"refinement: {refinement.converged} of "
                f"{counted(refinement.points, 'point')} converged in "
                f"{counted(refinement.iterations, 'iteration')}; {refinement.improved} "
                f"improved, {refinement.worse_than_start} worse than their start")
        not_worse = refinement.not_worse_than_original
        if not_worse is not None:
            line += (f"; {not_worse.points} of {not_worse.of} not worse than the original "
                     "point")
        parts.append(line)
    for g in report.gates:
        value = "" if g.value is None else f" (value {_number(g.value, '.6g')})"
        parts.append(f"gate {g.flag} {g.threshold:g}: "
                     f"{'passed' if g.passed else 'FAILED'}{value}")
    if report.per_image is not None:
        images = Table(title="per image (px)")
        names = [name for name, _ in reprojection.sets.items()]
        outliers = ({i: k for i, _, _, k in report.robust.per_image}
                    if report.robust is not None else None)
        for column in ("image", "obs", *[f"{k} mean" for k in names], "median angle",
                       *(["outliers"] if outliers is not None else [])):
            images.add_column(column, justify="left" if column == "image" else "right")
        for row in report.per_image:
            images.add_row(row.name, str(row.observations),
                           *[_number(s.mean) for _, s in row.errors.items()],
                           _number(row.median_angle),
                           *([str(outliers[row.index])] if outliers is not None else []))
        parts.append(images)
    if report.worst is not None:
        worst = Table(title="worst points (RMS px)" if report.worst_by == "error"
                      else "points with the smallest triangulation angle")
        # the columns of the sets measured (none when no point is listed)
        sets = [k for k, _ in report.worst[0].rms.items()] if report.worst else []
        for column in ("point", "lines", "status", *[f"{k}_rms" for k in sets], "angle"):
            worst.add_column(column, justify="right")
        for point in report.worst:
            worst.add_row(str(point.point), str(point.lines), point.status,
                          *[_number(v) for _, v in point.rms.items()], _number(point.angle))
        parts.append(worst)
    return Group(*parts)


# ----------------------------------------------------------------------------- info


def _models_table(info: ModelsInfo) -> Table:
    t = _table(f"lcfact info {info.path}: {len(info.models)} COLMAP models")
    for column in ("model", "cameras", "images", "points", "observations",
                   "mean track length"):
        t.add_column(column, justify="left" if column == "model" else "right")
    for m in info.models:
        if isinstance(m, UnreadableModel):
            t.add_row(m.path, f"unreadable: {m.error}", "", "", "", "")
            continue
        t.add_row(m.path, str(m.cameras), str(m.images), str(m.points),
                  str(m.observations), f"{m.mean_track_length:.3f}")
    return t


def info_tables(info: Info | ModelsInfo) -> Group:
    """Rich tables of an :class:`Info` (or, one row per model, of a :class:`ModelsInfo`):
    ``colmap model_analyzer``'s lines first, then lcfact's."""
    if isinstance(info, ModelsInfo):
        return Group(_models_table(info))
    t = _table(f"lcfact info {info.path}", show_header=False)
    t.add_row("format", info.format if info.conversion is None
              else f"{info.format} ({info.conversion.variant}), converted to COLMAP's conventions")
    unused = info.cameras - info.cameras_with_images
    t.add_row("cameras", f"{info.cameras}" + (f" ({unused} without images)" if unused else ""))
    if info.rigs_frames is not None:
        rf = info.rigs_frames
        t.add_row("rigs", str(rf.rigs))
        t.add_row("frames", f"{rf.frames} ({rf.registered_frames} registered)")
    t.add_row("images", f"{info.images} ({info.registered_images} registered)")
    t.add_row("LC classes of the images", ", ".join(
        f"{n} {k}" for k, n in info.classes.items() if n) or "-")
    t.add_row("points", str(info.points) + ("" if info.point_coordinates or not info.points
                                           else " (their tracks only, no coordinates)"))
    t.add_row("observations", str(info.observations))
    t.add_row("mean track length", _number(info.mean_track_length) or "-")
    t.add_row("mean observations per image", _number(info.mean_observations_per_image) or "-")
    stored = info.stored_error
    if stored is not None:
        t.add_row("mean reprojection error", "-" if stored.mean is None
                  else f"{_number(stored.mean)} px (stored)")
        t.add_row("stored errors", stored.sentence())
    if info.rig_frame_files:
        t.add_row("rig and frame files", ", ".join(info.rig_frame_files))
    parts: list[Any] = [t, *([] if info.conversion is None else info.conversion.lines())]
    if info.track_lengths:
        lengths = Table(title="track lengths")
        lengths.add_column("observations", justify="right")
        lengths.add_column("points", justify="right")
        for e in info.track_lengths:
            lengths.add_row(str(e.length), str(e.points))
        parts.append(lengths)
    if info.observations_per_image:
        per_image = Table(title="observations per image")
        per_image.add_column("observations", justify="right")
        per_image.add_column("images", justify="right")
        for b in info.observations_per_image:
            per_image.add_row(b.label(), str(b.images))
        parts.append(per_image)
    if info.camera_uses:
        models = Table(title="cameras")
        for column in ("id", "model", "size", "images", "params"):
            models.add_column(column, justify="left" if column in ("model", "params")
                              else "right")
        for m in info.camera_uses:
            models.add_row(str(m.camera_id), m.model, f"{m.width} x {m.height}",
                           str(m.images), " ".join(f"{p:.6g}" for p in m.params))
        parts.append(models)
    return Group(*parts)


def filter_table(summary: FilterSummary, title: str) -> Table:
    """What the point filter removed, rule by rule."""
    t = _table(title, show_header=False)
    for what, count in summary.rows():
        t.add_row(what, count)
    return t
