"""What a Dask worker runs: a chunk of cases of one mission, as rows of the results table.

The task carries the campaign as JSON (missions and vehicle included) and the case indices; the
worker rebuilds each case from them (:func:`.cases.case`), so a worker on another machine needs
nothing but the installed package. A case that cannot be set up, diverges or raises is a row
with its reason: a chunk never fails because of one case.
"""
from __future__ import annotations

import functools

from . import batch, cases, rows, single
from .setup import CaseError, setup_case
from .spec import Campaign

DT = single.DT


@functools.lru_cache(maxsize=4)
def _campaign(campaign_json: str) -> Campaign:
    return Campaign.from_json(campaign_json)


def run_chunk(campaign_json: str, indices: list[int], engine: str = "batch") -> list[dict]:
    """Rows of cases ``indices`` (one mission); ``engine`` "batch" (the compiled batch) or
    "single" (the per-case reference loop)."""
    campaign = _campaign(campaign_json)
    out: dict[int, dict] = {}
    ready = []
    for i in indices:
        case = cases.case(campaign, i)
        try:
            ready.append(setup_case(campaign, case))
        except (CaseError, ValueError, KeyError) as exc:
            out[i] = rows.row(campaign, case, None, f"invalid case: {exc}")
    flown = None
    if engine == "batch" and ready:
        try:
            flown = batch.fly_setups(ready, DT)
        except Exception:  # noqa: BLE001 - fall back to the reference loop, case by case
            flown = None
    for k, s in enumerate(ready):
        if flown is not None:
            metrics, failure = flown[k]
        else:
            try:
                result, failure = single.run_case(s, DT)
                metrics = result.metrics
            except Exception as exc:  # noqa: BLE001 - a row with its reason, not a lost campaign
                out[s.case.index] = rows.row(campaign, s.case, None, f"error: {type(exc).__name__}: {exc}")
                continue
        out[s.case.index] = rows.row(campaign, s.case, metrics, failure)
    return [out[i] for i in indices]
