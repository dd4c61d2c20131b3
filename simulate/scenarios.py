"""The paper's ring-road scenarios (Section 4) as ready-made configurations.

Mixed-autonomy arrangements are whole-ring arrangements of 120 vehicles (one cell), written
front to back: a CAV platoon is followed (behind it) by the HDVs listed after it.

* :func:`segregated`: all CAV platoons in one string, then all HDVs (``6x15,1x30``).
* :func:`evenly_mixed`: every platoon followed by ``k`` HDVs; the number of platoons ``P`` is
  chosen so that the last platoon is followed by ``k + r`` HDVs with the remainder
  ``r = total - P (N + k)`` as small in magnitude as possible and ``k + r >= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from stability import Arrangement, PlatoonModel, parse_arrangement

from .config import DelayNoise, RingConfig

if TYPE_CHECKING:
    from stability.base import CarFollowingModel
    from stability.platoon import Connection

__all__ = ["segregated", "evenly_mixed", "Scenario", "paper_scenarios", "scenario"]


def segregated(N: int, hdvs: int, total: int = 120) -> Arrangement:
    """CAV platoons of size ``N`` in one string, followed by ``hdvs`` HDVs.

    Raises
    ------
    ValueError
        When ``total - hdvs`` is not a multiple of ``N``.

    Examples
    --------
    >>> segregated(6, 30).label
    '6x15,1x30'
    """
    if not (isinstance(N, int) and N >= 2):
        raise ValueError(f"platoon size must be an integer >= 2, got {N!r}")
    if not (isinstance(hdvs, int) and 0 <= hdvs < total):
        raise ValueError(f"HDV count must be an integer in 0..{total - 1}, got {hdvs!r}")
    cavs = total - hdvs
    if cavs % N:
        raise ValueError(f"{cavs} CAVs ({total} vehicles minus {hdvs} HDVs) do not form platoons of {N}")
    spec = f"{N}x{cavs // N}" + (f",1x{hdvs}" if hdvs else "")
    return parse_arrangement(spec)


def evenly_mixed(N: int, k: int, total: int = 120) -> Arrangement:
    """CAV platoons of size ``N``, each followed by ``k`` HDVs, filling ``total`` vehicles.

    The last platoon absorbs the remainder (see the module docstring).

    Examples
    --------
    >>> a = evenly_mixed(6, 2); a.size, a.hdv_count
    (120, 30)
    >>> a = evenly_mixed(8, 6); a.size, a.hdv_count, a.platoons[-1].size
    (120, 48, 8)
    """
    if not (isinstance(N, int) and N >= 2):
        raise ValueError(f"platoon size must be an integer >= 2, got {N!r}")
    if not (isinstance(k, int) and k >= 0):
        raise ValueError(f"HDVs per platoon must be an integer >= 0, got {k!r}")
    best = None
    for P in range(1, total // N + 1):
        r = total - P * (N + k)
        if k + r >= 0 and (best is None or abs(r) < abs(best[1])):
            best = (P, r)
    if best is None:
        raise ValueError(f"no arrangement of platoons of {N} with {k} HDVs each fills {total} vehicles")
    P, r = best
    entries = []
    for i in range(P):
        followers = k + r if i == P - 1 else k
        entries.append(str(N))
        if followers:
            entries.append(f"1x{followers}")
    return parse_arrangement(",".join(entries))


@dataclass(frozen=True)
class Scenario:
    """One of the paper's experiments.

    Attributes
    ----------
    name : str
        Short identifier (``ringsim --scenario NAME``).
    description : str
        What the paper shows.
    model : stability.PlatoonModel
    arrangement : stability.Arrangement
    delay_noise : DelayNoise, optional
    """

    name: str
    description: str
    model: PlatoonModel
    arrangement: Arrangement
    delay_noise: DelayNoise | None = None

    def config(self, **changes: Any) -> RingConfig:
        """The paper's run of this scenario (any :class:`.RingConfig` field overridable)."""
        kw: dict[str, Any] = dict(model=self.model, arrangement=self.arrangement,
                                  delay_noise=self.delay_noise)
        kw.update(changes)
        return RingConfig(**kw)


def paper_scenarios(base: CarFollowingModel | None = None) -> dict[str, Scenario]:
    """Every ring-road scenario of the paper's Section 4, by name.

    Parameters
    ----------
    base : stability.CarFollowingModel, optional
        Base law of all scenarios; default the OVM with the cosine OVF ``(7, 37, 20)``.

    Examples
    --------
    >>> sorted(paper_scenarios())[:3]
    ['evenly-N6-k2', 'evenly-N6-k3', 'evenly-N8-k5']
    """
    from stability import ovm

    base = ovm() if base is None else base

    def model(conn: Connection, **kw: Any) -> PlatoonModel:
        return PlatoonModel(conn, base=base, **kw)

    out: list[Scenario] = []
    for N in (2, 3, 4, 5):
        out.append(Scenario(f"none-N{N}", f"no connection, platoons of {N} (Fig. sim1-1-1)",
                            model("none"), Arrangement.uniform(N)))
    for N in (2, 3, 4):
        out.append(Scenario(f"front-N{N}", f"front connection, platoons of {N} (Fig. sim1-1-2)",
                            model("front"), Arrangement.uniform(N)))
    out.append(Scenario("twoway-N2", "two-way connection, platoons of 2 (Fig. sim1-1-2)",
                        model("twoway"), Arrangement.uniform(2)))
    for td in (0.35, 0.8, 1.2, 1.6):
        out.append(Scenario(f"twoway-N4-td{td:g}", f"two-way, platoons of 4, delay {td:g} s (Fig. sim1-2-1)",
                            model("twoway", delay=td), Arrangement.uniform(4)))
    for t0 in (0.6, 1.0):
        out.append(Scenario(f"twoway-N4-td{t0:g}+rd", f"two-way, platoons of 4, delay {t0:g} s + r_d (Fig. sim1-2-2)",
                            model("twoway", delay=t0), Arrangement.uniform(4), DelayNoise()))
    for N, hdvs in ((6, 30), (6, 36), (8, 32), (8, 40)):
        out.append(Scenario(f"segregated-N{N}-h{hdvs}", f"segregated, platoons of {N}, {hdvs} HDVs (Fig. sim2-1-1)",
                            model("none"), segregated(N, hdvs)))
    for N, k in ((6, 2), (6, 3), (8, 5), (8, 6)):
        arr = evenly_mixed(N, k)
        out.append(Scenario(f"evenly-N{N}-k{k}",
                            f"evenly mixed, platoons of {N} each followed by {k} HDVs "
                            f"({arr.hdv_count} HDVs; Fig. sim2-2-1)", model("none"), arr))
    return {s.name: s for s in out}


def scenario(name: str) -> Scenario:
    """The paper's scenario ``name`` (see :func:`paper_scenarios`).

    Raises
    ------
    ValueError
        For an unknown name, listing the known ones.
    """
    known = paper_scenarios()
    if name not in known:
        raise ValueError(f"unknown scenario {name!r}: expected one of {', '.join(known)}")
    return known[name]
