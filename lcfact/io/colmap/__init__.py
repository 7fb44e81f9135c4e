"""COLMAP sparse models: the format (:mod:`.format`), the exact parser (:mod:`.parse`), the
streaming reader (:mod:`.stream`) and the writers (:mod:`.write`)."""

from lcfact.io.colmap.parse import (
    ColmapSource,
    SeveralModels,
    locate,
    model_part_files,
    read,
)

__all__ = ["ColmapSource", "SeveralModels", "locate", "model_part_files", "read"]
