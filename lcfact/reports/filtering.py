"""What COLMAP's point filtering removed: the ``lcfact.filter/1`` report, and its section in
the triangulation report."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from lcfact.conventions import FILTER_SCHEMA, VERSION
from lcfact.kernels.filtering import Filtered, Thresholds
from lcfact.reports.conversion import Conversion

JSON = dict[str, Any]


@dataclass(frozen=True)
class FilterSummary:
    """The thresholds, the counts before and after, and what each rule removed."""

    thresholds: Thresholds
    points: int
    observations: int
    kept_points: int
    kept_observations: int
    removed_observations_error: int
    removed_observations_depth: int
    deleted_points_error: int
    deleted_points_angle: int
    deleted_points_short: int
    deleted_observations: int
    mean_error_kept: float | None

    @classmethod
    def of(cls, filtered: Filtered, thresholds: Thresholds) -> FilterSummary:
        kept = filtered.keep_point
        errors = filtered.error[kept]
        total_kept_obs = int(filtered.keep_observation.sum())
        return cls(
            thresholds=thresholds,
            points=len(kept),
            observations=len(filtered.keep_observation),
            kept_points=int(kept.sum()),
            kept_observations=total_kept_obs,
            removed_observations_error=filtered.removed_observations_error,
            removed_observations_depth=filtered.removed_observations_depth,
            deleted_points_error=filtered.deleted_points_error,
            deleted_points_angle=filtered.deleted_points_angle,
            deleted_points_short=filtered.deleted_points_short,
            deleted_observations=filtered.deleted_observations,
            mean_error_kept=float(np.mean(errors)) if len(errors) else None,
        )

    def to_json(self) -> JSON:
        t = self.thresholds
        return {
            "thresholds": {"max_reproj_error_px": t.max_reproj_error,
                           "min_tri_angle_deg": t.min_tri_angle,
                           "min_track_length": t.min_track_length},
            "before": {"points": self.points, "observations": self.observations},
            "after": {"points": self.kept_points, "observations": self.kept_observations,
                      "mean_reprojection_error": self.mean_error_kept},
            "removed": {
                "observations_large_error": self.removed_observations_error,
                "observations_negative_depth": self.removed_observations_depth,
                "points_large_error": self.deleted_points_error,
                "points_small_angle": self.deleted_points_angle,
                "points_short_track": self.deleted_points_short,
                "observations_of_deleted_points": self.deleted_observations,
            },
        }

    def rows(self) -> list[tuple[str, str]]:
        """(what, count) rows for the human table."""
        t = self.thresholds
        return [
            ("points", f"{self.points} -> {self.kept_points}"),
            ("observations", f"{self.observations} -> {self.kept_observations}"),
            (f"observations with error > {t.max_reproj_error:g} px",
             f"{self.removed_observations_error} unlinked "
             f"({self.removed_observations_depth} at negative depth)"),
            ("points left with < 2 good observations", str(self.deleted_points_error)),
            (f"points with angle < {t.min_tri_angle:g} deg", str(self.deleted_points_angle)),
            (f"points with track < {t.min_track_length}", str(self.deleted_points_short)),
            ("mean reprojection error kept (px)",
             "-" if self.mean_error_kept is None else f"{self.mean_error_kept:.4f}"),
        ]


@dataclass(frozen=True)
class FilterReport:
    """``lcfact filter``'s report: the input, the output and the filter's summary."""

    path: str
    format: str
    output: str
    summary: FilterSummary
    conversion: Conversion | None = None

    SCHEMA: ClassVar[str] = FILTER_SCHEMA

    def to_json(self) -> JSON:
        conversion = {} if self.conversion is None else self.conversion.input_json()
        return {"schema": self.SCHEMA, "lcfact_version": VERSION,
                "input": {"path": self.path, "format": self.format, **conversion},
                "output": self.output, **self.summary.to_json()}
