"""``ruvifist-hil sweep``: a campaign of offline runs on Dask, its results table and report."""
from __future__ import annotations

import argparse
import os
import sys
import threading
from pathlib import Path

from ruvifist_hil import signals


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return n


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help="a campaign: missions over currents, vehicle uncertainty, faults, gains (Dask)",
        description="Fly every case of a campaign file (grids and seeded distributions of factors, "
                    "docs/campaigns.md) on a local Dask cluster or an existing scheduler; results "
                    "(one row per case) in DIR/results.csv and .parquet, written as cases finish, "
                    "and a report in DIR/report/. With DIR and --rerun CASE_ID: that case again, "
                    "with the full outputs of `ruvifist-hil run`.")
    p.add_argument("source", help="campaign YAML, or a campaign's output folder (with --rerun, --report)")
    p.add_argument("--out", help="output folder of the campaign (created)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="local Dask workers (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="submit to this Dask scheduler (tcp://host:8786) instead of a local cluster")
    p.add_argument("--resume", action="store_true",
                   help="complete an interrupted campaign in --out (finished cases are kept)")
    p.add_argument("--rerun", metavar="CASE_ID", help="fly one case of the campaign in SOURCE again")
    p.add_argument("--report", action="store_true", help="(re)write the report of the campaign in SOURCE")
    p.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    p.add_argument("--no-plots", action="store_true", help="--rerun: skip the PNG plots")
    p.add_argument("--engine", choices=("batch", "single"), default="batch",
                   help="batch: many cases per compiled call (default); single: the per-case loop")
    p.set_defaults(func=main)


def _err(text: str) -> int:
    print(f"ruvifist-hil sweep: {text}", file=sys.stderr)
    return 2


def main(args: argparse.Namespace) -> int:
    from ruvifist_hil.campaign.spec import CampaignError, load_campaign
    from ruvifist_hil.campaign.store import Store, StoreError, disk_shortfall

    if args.rerun:
        return _rerun(args)
    if args.report:
        return _report(Path(args.source))
    if not args.out:
        return _err("--out DIR is required to run a campaign (or give a campaign folder with --rerun/--report)")
    from ruvifist_hil.commands.outputs import writable_dir

    if args.workers and not args.scheduler:
        from ruvifist_hil.campaign.engine import local_workers

        cores = local_workers()
        if args.workers > cores:  # 64 on 2 cores: 9 min of worker start-up, then a time-out
            return _err(f"--workers {args.workers}: more than the {cores} cores this process may "
                        "use (each worker is one single-threaded process: more only compete for "
                        f"the cores); give at most {cores}, or --scheduler for more machines")
    why = writable_dir(Path(args.out))
    if why:
        return _err(f"--out: {why}")
    try:
        campaign = load_campaign(args.source)
        short = disk_shortfall(campaign, args.out)
        if short:
            return _err(short)
        store = Store(args.out)
        done = store.start(campaign, Path(args.source).read_text(), args.resume)
    except (CampaignError, StoreError) as exc:
        return _err(str(exc))
    return _sweep(args, campaign, store, done)


def _sweep(args, campaign, store, done: set[int]) -> int:
    from ruvifist_hil.campaign import engine
    from ruvifist_hil.campaign.progress import Progress

    total = campaign.n_cases
    todo = [i for i in range(total) if i not in done]
    failures = 0
    if done:
        table = store.table()
        failures = int((~table["success"].astype(bool)).sum())
    where = args.scheduler or f"a local Dask cluster of {args.workers or engine.local_workers()} workers"
    from ruvifist_hil.campaign.store import _size, estimate_bytes

    print(f"{campaign.name}: {total} cases ({len(done)} done, {len(todo)} to fly) on {where}; "
          f"results about {_size(estimate_bytes(campaign))}", flush=True)
    stop = threading.Event()

    def on_signal() -> None:  # Ctrl-C, SIGTERM, SIGHUP: finished cases are kept
        stop.set()
        # said at once (closing a cluster takes seconds, one still starting up longer); os.write,
        # not print: the handler may run while the main thread is inside a write to stderr
        os.write(2, f"\nruvifist-hil sweep: {signals.name(signals.received())}: stopping (the "
                    "finished cases are kept, the Dask cluster is being closed) ...\n".encode())

    signals.on_stop(on_signal)
    progress = Progress(total, len(done), failures)
    try:
        outcome = engine.run(campaign, store, todo, progress, stop, workers=args.workers,
                             scheduler=args.scheduler, engine=args.engine)
    except OSError as exc:
        if not done and not store.done():
            store.discard()  # nothing flown: the same command works again once the cluster does
        else:
            store.finish()
        what = (f"cannot reach the Dask scheduler {args.scheduler}" if args.scheduler
                else "the local Dask cluster did not start")
        print(f"ruvifist-hil sweep: {what}: {exc}", file=sys.stderr)
        return 1
    finally:
        progress.close()
    n = store.finish()
    if outcome.interrupted:
        print(f"interrupted: {n} of {total} cases kept in {store.dir}; "
              f"`ruvifist-hil sweep {args.source} --out {store.dir} --resume` flies the other "
              f"{total - n}", file=sys.stderr)
        return 1
    print(f"{n} cases in {store.csv} and {store.parquet}")
    if not args.no_report:
        _report(store.dir)
    return 0


def _report(out_dir: Path) -> int:
    from ruvifist_hil.campaign.store import Store, StoreError

    try:
        from ruvifist_hil.campaign.report import write_report
        html = write_report(Store(out_dir))
    except StoreError as exc:
        return _err(str(exc))
    print(f"report: {html}")
    return 0


def _rerun(args) -> int:
    from ruvifist_hil.campaign.rerun import rerun
    from ruvifist_hil.campaign.store import StoreError

    try:
        row, folder, diffs = rerun(args.source, args.rerun, plots=not args.no_plots)
    except (StoreError, ValueError, IndexError) as exc:
        return _err(str(exc))
    state = "success" if row["success"] else f"failure: {row['failure_reason']}"
    print(f"{row['case_id']} ({row['mission']}): {state}")
    if folder is not None:
        print(f"  outputs in {folder}/ (run.csv, {'' if args.no_plots else 'xy.png, xy_time.png, errors.png, forces.png, motors.png, '}metrics.json)")
    if diffs is None:
        print("  (the campaign has no row for this case yet)")
        return 0
    if diffs:
        print(f"  DIFFERS from the campaign's row: {diffs}", file=sys.stderr)
        return 1
    print("  identical to the campaign's row (every column)")
    return 0
