"""``ruvifist-hil sweep DIR --rerun CASE_ID``: one case again, with the full outputs of
``ruvifist-hil run`` (run.csv, the PNG plots, metrics.json) in ``DIR/cases/CASE_ID/``, and its
row compared with the campaign's, column by column."""
from __future__ import annotations

import math
from pathlib import Path

from . import cases, rows, single
from .setup import CaseError, setup_case
from .store import Store


def command(out_dir, case_id: str) -> str:
    return f"ruvifist-hil sweep {out_dir} --rerun {case_id}"


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if a is None and isinstance(b, float) and math.isnan(b) or b is None and isinstance(a, float) and math.isnan(a):
        return True
    return a == b


def rerun(out_dir, case_id: str, plots: bool = True):
    """Fly the case; returns (row, output folder, differences from the stored row or None if
    the campaign has no row for it yet)."""
    from ruvifist_hil.offline import write_outputs

    store = Store(out_dir)
    campaign = store.campaign()
    case = cases.case(campaign, cases.index_of(case_id))
    folder = Path(out_dir) / "cases" / case.case_id
    try:
        setup = setup_case(campaign, case)
    except CaseError as exc:
        row = rows.row(campaign, case, None, f"invalid case: {exc}")
        folder = None
    else:
        result, failure = single.run_case(setup)
        result.metrics["campaign_case"] = {"case_id": case.case_id, "seed": case.seed, **case.values}
        write_outputs(result, folder, title=f"{setup.mission_name} {case.case_id}", plots=plots)
        row = rows.row(campaign, case, result.metrics, failure)
    table = store.table()
    if table.empty or case.case_id not in set(table["case_id"]):
        return row, folder, None
    stored = table[table["case_id"] == case.case_id].iloc[0].to_dict()
    diffs = {k: (stored.get(k), v) for k, v in row.items() if not _same(_py(stored.get(k)), v)}
    return row, folder, diffs


def _py(v):
    return v.item() if hasattr(v, "item") else v


__all__ = ["rerun", "command"]
