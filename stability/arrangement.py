"""Arrangements of platoons around the ring: a repeating CELL of platoons.

A cell is written front to back, in the order the platoons pass a fixed observer: ``6,1,1`` is
a platoon of six CAVs followed by two HDVs. ``SIZExCOUNT`` repeats an entry: ``6x15,1x30`` is
fifteen platoons of six followed by thirty HDVs (a whole 120-vehicle ring). In an arrangement
spec a size of 1 is an HDV (human driver, no communication); :meth:`Arrangement.uniform` builds
rings of identical CAV platoons, where size 1 means a connected single CAV (Zhu et al. 2018).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

__all__ = ["Platoon", "Arrangement", "parse_arrangement"]


@dataclass(frozen=True)
class Platoon:
    """A platoon of ``size`` vehicles; ``cav=False`` marks a human-driven vehicle (size 1)."""

    size: int
    cav: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.size, int) and self.size >= 1):
            raise ValueError(f"platoon size must be an integer >= 1, got {self.size!r}")
        if not self.cav and self.size != 1:
            raise ValueError(f"an HDV is a platoon of size 1, got size {self.size}")


@dataclass(frozen=True)
class Arrangement:
    """A cell of platoons, front to back, repeated around the ring.

    Examples
    --------
    >>> cell = parse_arrangement("6,1,1")
    >>> cell.size, cell.label
    (8, '6,1,1')
    >>> Arrangement.uniform(4).label
    '4'
    """

    platoons: tuple[Platoon, ...]

    def __post_init__(self) -> None:
        if not self.platoons:
            raise ValueError("an arrangement needs at least one platoon")

    @classmethod
    def uniform(cls, N: int) -> Arrangement:
        """A cell of one CAV platoon of size ``N`` (identical platoons around the ring)."""
        if isinstance(N, bool) or not isinstance(N, int) or N < 1:
            raise ValueError(f"platoon size N must be an integer >= 1, got {N!r}")
        return cls((Platoon(N, cav=True),))

    @property
    def size(self) -> int:
        """Vehicles in one cell."""
        return sum(pl.size for pl in self.platoons)

    @property
    def is_uniform(self) -> bool:
        """All platoons equal."""
        return len(set(self.platoons)) == 1

    @property
    def hdv_count(self) -> int:
        """Human-driven vehicles in one cell."""
        return sum(1 for pl in self.platoons if not pl.cav)

    @property
    def label(self) -> str:
        """Compact spec that :func:`parse_arrangement` reads back (runs written ``SIZExCOUNT``)."""
        toks = ["1c" if (pl.cav and pl.size == 1) else str(pl.size) for pl in self.platoons]
        out: list[str] = []
        for tok, run in itertools.groupby(toks):
            count = len(list(run))
            out.extend([f"{tok}x{count}"] if count > 2 else [tok] * count)
        return ",".join(out)


_TOKEN = re.compile(r"^\s*(\d+)(c?)\s*(?:[x*]\s*(\d+))?\s*$", re.IGNORECASE)


def parse_arrangement(spec: str) -> Arrangement:
    """Parse ``"6,1,1"``, ``"[6,1,1]"`` or ``"6x15,1x30"`` into an :class:`Arrangement`.

    ``SIZE`` is a platoon of that many CAVs (``1`` is an HDV, ``1c`` a single connected CAV);
    ``SIZExCOUNT`` repeats it ``COUNT`` times. Entries run front to back.

    Raises
    ------
    ValueError
        With the offending token, for anything else.

    Examples
    --------
    >>> [p.size for p in parse_arrangement("2x2,1").platoons]
    [2, 2, 1]
    """
    text = spec.strip()
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    if not text.strip():
        raise ValueError(f"malformed arrangement {spec!r}: expected e.g. '4', '6,1,1' or '6x15,1x30'")
    platoons: list[Platoon] = []
    for tok in text.split(","):
        m = _TOKEN.match(tok)
        if not m:
            raise ValueError(
                f"malformed arrangement {spec!r}: token {tok.strip()!r} is not SIZE or SIZExCOUNT "
                "with positive integers (e.g. '6,1,1' or '6x15,1x30')"
            )
        size, cav_flag, count = int(m.group(1)), bool(m.group(2)), int(m.group(3) or 1)
        if size < 1 or count < 1:
            raise ValueError(
                f"malformed arrangement {spec!r}: token {tok.strip()!r} needs SIZE >= 1 and COUNT >= 1"
            )
        if cav_flag and size != 1:
            raise ValueError(f"malformed arrangement {spec!r}: the suffix 'c' is only for size 1 ('1c')")
        cav = size > 1 or cav_flag
        platoons.extend([Platoon(size, cav)] * count)
    return Arrangement(tuple(platoons))
