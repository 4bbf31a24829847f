"""A campaign expanded into cases: missions x grid points x Monte Carlo samples.

Case ``i`` depends only on the campaign and ``i``: its random factors are drawn from its own
generator, seeded by ``(campaign seed, i)`` (NumPy's SeedSequence), in the order the factors
are written. So a case is the same whichever worker runs it, in whatever order, and ``--rerun``
rebuilds it from the campaign alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .spec import Campaign, Factor


@dataclass(frozen=True)
class Case:
    index: int
    mission: int  # index into campaign.missions
    seed: int  # the case's own generator seed
    values: dict  # factor name -> value (every factor of the campaign)

    @property
    def case_id(self) -> str:
        return case_id(self.index)


def case_id(index: int) -> str:
    return f"c{index:06d}"


def index_of(case_id_text: str) -> int:
    """The index of a case id (``c000042`` -> 42); ValueError if it is not one."""
    text = case_id_text.strip()
    if not (text.startswith("c") and text[1:].isdigit()):
        raise ValueError(f"{case_id_text!r} is not a case id (like c000042)")
    return int(text[1:])


def _draw(f: Factor, rng: np.random.Generator) -> float:
    if f.dist == "uniform":
        return float(rng.uniform(f.args[0], f.args[1]))
    if f.dist == "normal":
        return float(rng.normal(f.args[0], f.args[1]))
    return float(f.args[int(rng.integers(len(f.args)))])


def case(campaign: Campaign, index: int) -> Case:
    """Case ``index`` of the campaign (0 <= index < campaign.n_cases)."""
    if not 0 <= index < campaign.n_cases:
        raise IndexError(f"case {case_id(index)} is not in this campaign of {campaign.n_cases} cases")
    grid = campaign.grid_factors
    sizes = [len(campaign.missions)] + [len(f.grid) for f in grid] + [campaign.samples]
    digits = np.unravel_index(index, sizes)  # mission outermost, samples innermost
    seed = int(np.random.SeedSequence([campaign.seed, index]).generate_state(1)[0])
    rng = np.random.default_rng(seed)
    values = {}
    at = dict(zip((f.name for f in grid), (f.grid[int(d)] for f, d in zip(grid, digits[1:-1]))))
    for f in campaign.factors:  # the file's order, so the draws do not depend on the grid
        values[f.name] = at[f.name] if not f.random else _draw(f, rng)
    return Case(index, int(digits[0]), seed, values)


def all_cases(campaign: Campaign):
    for i in range(campaign.n_cases):
        yield case(campaign, i)


def varied(campaign: Campaign) -> list[str]:
    """Names of the factors that take more than one value."""
    return [f.name for f in campaign.factors if f.random or len(f.grid) > 1]


__all__ = ["Case", "case", "all_cases", "case_id", "index_of", "varied"]
