"""What converting an input to COLMAP's conventions did, as ``info`` and ``triangulate`` say it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lcfact.io.converted import ConvertedSource
from lcfact.scene import Source
from lcfact.words import counted


@dataclass(frozen=True)
class Conversion:
    """The variant of a converted format, its notes and its unreconstructed images.

    Attributes
    ----------
    variant : str
    notes : tuple of str
    unreconstructed : tuple of (str, str)
        (image name, reason), in file order.
    """

    variant: str
    notes: tuple[str, ...]
    unreconstructed: tuple[tuple[str, str], ...]

    @classmethod
    def of(cls, source: Source | None) -> Conversion | None:
        """The conversion a scene's source records; None for the formats read natively."""
        if not isinstance(source, ConvertedSource):
            return None
        return cls(source.variant, source.notes,
                   tuple((u.name, u.reason) for u in source.unreconstructed))

    def input_json(self) -> dict[str, Any]:
        """The keys added to a document's ``input`` object."""
        return {"variant": self.variant, "notes": list(self.notes),
                "unreconstructed_images": [{"name": n, "reason": r}
                                           for n, r in self.unreconstructed]}

    def lines(self) -> list[str]:
        """The conversion in sentences, for the human tables."""
        out = [f"note: {n}" for n in self.notes]
        if self.unreconstructed:
            shown = ", ".join(f"{n} ({r})" for n, r in self.unreconstructed[:10])
            more = len(self.unreconstructed) - 10
            out.append(f"{counted(len(self.unreconstructed), 'image')} not reconstructed: {shown}"
                       + (f", and {more} more" if more > 0 else ""))
        return out
