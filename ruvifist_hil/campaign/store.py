"""The results directory of a campaign, written as cases finish and read back by --resume.

Layout of ``DIR``:

* ``campaign.yaml`` (the file as given) and ``campaign.json`` (the validated campaign, missions
  and vehicle included: what ``--resume`` and ``--rerun`` fly);
* ``parts/part-NNNNNN.parquet``, one per finished chunk, each written to a temporary name and
  renamed, so a part either holds whole rows or does not exist (a kill loses only the chunks
  being flown);
* ``results.csv``, appended chunk by chunk, and at the end (or on an interruption)
  ``results.csv`` and ``results.parquet`` rewritten whole, sorted by case id;
* ``report/`` and ``cases/CASE_ID/`` (reruns).
"""
from __future__ import annotations

import os
from pathlib import Path

from .spec import Campaign


class StoreError(ValueError):
    """A results directory that cannot take this campaign (another campaign, not resumable)."""


#: Disk of the results, bytes (measured with pandas/pyarrow on the example campaign's rows, 37
#: columns): per row and column ~15 in results.csv and ~5 in each Parquet copy (results.parquet,
#: parts/), rounded up; and per Parquet file ~23 kB of its own (schema, metadata, statistics).
BYTES_PER_CELL = 30
BYTES_PER_PART = 25_000


def estimate_bytes(campaign: Campaign, workers: int = 2) -> int:
    """About how much disk the results of ``campaign`` take (reruns and report not counted), with
    the chunks of :func:`.engine.chunks` on ``workers`` workers (a part per chunk)."""
    from .engine import chunk_sizes
    from .rows import columns

    n = campaign.n_cases
    per_mission = n // len(campaign.missions)
    parts = len(campaign.missions) * sum(1 for _ in chunk_sizes(per_mission, workers)) + 1
    return n * len(columns(campaign)) * BYTES_PER_CELL + parts * BYTES_PER_PART


def disk_shortfall(campaign: Campaign, out_dir: str | Path, free: int | None = None) -> str | None:
    """Why the results would not fit on the disk of ``out_dir`` (None if they do)."""
    import shutil

    need = estimate_bytes(campaign)
    if free is None:
        where = next(p for p in (Path(out_dir).absolute(), *Path(out_dir).absolute().parents) if p.exists())
        free = shutil.disk_usage(where).free
    if need <= free:
        return None
    return (f"the results of {campaign.n_cases:,} cases need about {_size(need)} and {out_dir} has "
            f"{_size(free)} free: fewer cases, or --out on a larger disk")


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # pragma: no cover


class Store:
    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir)
        self.parts = self.dir / "parts"
        self.csv = self.dir / "results.csv"
        self.parquet = self.dir / "results.parquet"

    # ------------------------------------------------------------------ campaign
    def campaign(self) -> Campaign:
        try:
            return Campaign.from_json((self.dir / "campaign.json").read_text())
        except FileNotFoundError:
            raise StoreError(f"{self.dir} holds no campaign (no campaign.json)") from None

    def exists(self) -> bool:
        return (self.dir / "campaign.json").exists()

    def start(self, campaign: Campaign, source_text: str, resume: bool) -> set[int]:
        """Prepare the directory; returns the indices of the cases already done."""
        if self.exists():
            stored = self.campaign()
            if not resume:
                done = len(self.done())
                raise StoreError(f"{self.dir} already holds campaign {stored.name!r} ({done} of "
                                 f"{stored.n_cases} cases done): --resume completes it, or give "
                                 "another --out")
            if stored.digest != campaign.digest:
                raise StoreError(f"{self.dir} holds another campaign ({stored.name!r}, a different "
                                 "file, mission or vehicle): --resume continues only the same campaign")
            done = self.done()
            self.write_csv()  # drops a row torn by a kill
            return done
        others = sorted(p.name for p in self.dir.iterdir()) if self.dir.is_dir() else []
        # what a start killed before campaign.json was written leaves (a fresh start redoes it)
        others = [n for n in others if n not in _STARTED or (n == "parts" and any(self.parts.iterdir()))]
        if others:  # results.csv is appended to: another file of that name would be corrupted
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise StoreError(f"{self.dir} is not empty ({shown}) and holds no campaign: give a new "
                             "or empty folder to --out")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.parts.mkdir(exist_ok=True)
        (self.dir / "campaign.yaml").write_text(source_text)
        _atomic_write(self.dir / "campaign.json", campaign.to_json() + "\n")
        return set()

    def discard(self) -> None:
        """Remove what :meth:`start` wrote, for a campaign of which no case was flown (the folder
        itself too if that leaves it empty)."""
        if self.parts.is_dir() and not any(self.parts.iterdir()):
            self.parts.rmdir()
        for name in ("campaign.json", "campaign.yaml"):
            (self.dir / name).unlink(missing_ok=True)
        if self.dir.is_dir() and not any(self.dir.iterdir()):
            self.dir.rmdir()

    # ------------------------------------------------------------------ rows
    def add(self, campaign: Campaign, rows: list[dict]) -> None:
        """One finished chunk: a Parquet part (atomically) and its rows appended to the CSV."""
        import pandas as pd

        from .rows import columns

        df = pd.DataFrame(rows, columns=columns(campaign))
        first = min(int(r["case_id"][1:]) for r in rows)
        part = self.parts / f"part-{first:06d}.parquet"
        tmp = part.with_suffix(".tmp")
        df.to_parquet(tmp, index=False)
        os.replace(tmp, part)
        new = not self.csv.exists()
        df.to_csv(self.csv, mode="a", header=new, index=False)

    def table(self):
        """Every finished row, sorted by case id (pandas DataFrame; empty if none)."""
        import pandas as pd

        files = sorted(self.parts.glob("part-*.parquet"))
        if not files:
            return pd.DataFrame()
        df = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
        return df.drop_duplicates("case_id", keep="last").sort_values("case_id", ignore_index=True)

    def done(self) -> set[int]:
        df = self.table()
        return set() if df.empty else {int(c[1:]) for c in df["case_id"]}

    def write_csv(self) -> None:
        df = self.table()
        if not df.empty:
            tmp = self.csv.with_suffix(".tmp")
            df.to_csv(tmp, index=False)
            os.replace(tmp, self.csv)

    def finish(self) -> int:
        """results.csv and results.parquet whole and sorted; returns the number of rows."""
        df = self.table()
        if df.empty:
            return 0
        self.write_csv()
        tmp = self.parquet.with_suffix(".tmp")
        df.to_parquet(tmp, index=False)
        os.replace(tmp, self.parquet)
        return len(df)


#: entries of a folder whose campaign was being started when it was killed
_STARTED = ("parts", "campaign.yaml", "campaign.json.tmp")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
