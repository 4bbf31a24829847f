"""`ruvifist-hil sweep` end to end on real local Dask clusters: worker counts, a kill and
--resume, reruns."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time

import pandas as pd

from ruvifist_hil import cli
from ruvifist_hil.campaign.store import Store

from tests.support.campaign import scale


def _table(out):
    return pd.read_parquet(out / "results.parquet")


def test_the_reference_run_has_every_case_once_with_csv_and_parquet_equal(reference_run):
    df = _table(reference_run)
    assert list(df["case_id"]) == [f"c{i:06d}" for i in range(24)]
    csv = pd.read_csv(reference_run / "results.csv", keep_default_na=False,
                      na_values=[""]).fillna({"failure_reason": ""})
    assert list(csv["case_id"]) == list(df["case_id"])
    assert (csv["max_cross_track_m"] == df["max_cross_track_m"]).all()  # CSV floats round-trip
    assert df["completed"].any() and df["success"].any()
    failed = df[~df["success"]]
    assert (failed["failure_reason"] != "").all()  # every failure says why


def test_a_worker_killed_mid_chunk_has_its_cases_flown_again(campaign_file, cluster, reference_run,
                                                             tmp_path):
    from distributed import Client

    out = tmp_path / "worker_killed"
    killed = []
    client = Client(cluster.scheduler_address)

    def kill_a_busy_worker():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy and list((out / "parts").glob("part-*.parquet")):
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)  # the nanny starts a new worker
                killed.append(pid)
            time.sleep(0.01)

    killer = threading.Thread(target=kill_a_busy_worker)
    killer.start()
    try:  # the per-case loop: chunks long enough to be killed in the middle
        assert cli.main(["sweep", str(campaign_file), "--out", str(out), "--scheduler",
                         cluster.scheduler_address, "--engine", "single", "--no-report"]) == 0
    finally:
        killed.append(None)  # ends the killer if it never fired
        killer.join(timeout=60)
        client.close()
    assert killed[0] is not None, "no worker was busy after the first chunk"
    assert _table(out).equals(_table(reference_run))


def test_three_random_cases_rerun_identical_with_the_outputs_of_run(reference_run, capsys):
    ids = random.Random(7).sample([f"c{i:06d}" for i in range(24)], 3)
    for k, case_id in enumerate(ids):
        args = ["sweep", str(reference_run), "--rerun", case_id] + ([] if k == 0 else ["--no-plots"])
        assert cli.main(args) == 0, capsys.readouterr()
        assert "identical to the campaign's row" in capsys.readouterr().out
        folder = reference_run / "cases" / case_id
        assert (folder / "run.csv").exists() and (folder / "metrics.json").exists()
    assert (reference_run / "cases" / ids[0] / "xy.png").exists()


def test_a_killed_sweep_resumed_on_one_worker_equals_the_two_worker_run(campaign_file, cluster,
                                                                       reference_run, tmp_path):
    """The sweep process SIGKILLed mid-campaign (its chunks in flight lost), --resume on the
    cluster scaled to 1 worker, and the table is the reference's to the bit: finished cases were
    kept, the rest flown by one process, and neither the worker count (1 here, 2 there), the
    order of completion nor the engine (per-case loop, then batch kernel) changed a row."""
    out = tmp_path / "killed"
    # on the session's cluster (no start-up to wait for), with the per-case loop: 6x slower
    # than the batch kernel, so that the kill lands while chunks are still being flown
    cmd = [sys.executable, "-m", "ruvifist_hil.cli", "sweep", str(campaign_file), "--out", str(out),
           "--scheduler", cluster.scheduler_address, "--engine", "single", "--no-report"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "parts").glob("part-*.parquet")):  # the first chunk is stored
            assert proc.poll() is None, "the sweep ended before its first chunk"
            assert time.monotonic() < deadline
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=60)
    kept = Store(out).done()
    assert 0 < len(kept) < 24
    assert cli.main(["sweep", str(campaign_file), "--out", str(out), "--no-report"]) == 2  # not without --resume
    scale(cluster, 1)  # the reference ran on 2 (the scale-down costs no start-up)
    assert cli.main(["sweep", str(campaign_file), "--out", str(out), "--scheduler",
                     cluster.scheduler_address, "--resume", "--no-report"]) == 0
    assert _table(out).equals(_table(reference_run))
    assert (out / "results.csv").read_bytes() == (reference_run / "results.csv").read_bytes()


def test_a_stop_while_the_cluster_starts_submits_nothing_and_keeps_the_folder_resumable(
        campaign_file, cluster, tmp_path, monkeypatch):
    """Operator trial 7: Ctrl-C 2.5 s into a sweep (the local cluster still starting) submitted
    every chunk and closed the cluster under them: 60 lines of Dask tracebacks. A stop signal
    that arrives while the cluster starts (here: set by client_for itself) submits nothing."""
    from ruvifist_hil.campaign import engine
    from ruvifist_hil.campaign.progress import Progress
    from ruvifist_hil.campaign.spec import load_campaign

    stop = threading.Event()
    submitted = []
    real = engine.client_for

    def starting_cluster(workers, scheduler):
        client, c = real(workers, scheduler)
        stop.set()  # the signal handler's work, as the start-up ends
        submit = client.submit
        client.submit = lambda *a, **k: submitted.append(k["key"]) or submit(*a, **k)
        return client, c

    monkeypatch.setattr(engine, "client_for", starting_cluster)
    campaign = load_campaign(campaign_file)
    store = Store(tmp_path / "out")
    store.start(campaign, campaign_file.read_text(), False)
    outcome = engine.run(campaign, store, list(range(campaign.n_cases)), Progress(24), stop,
                         scheduler=cluster.scheduler_address)
    assert outcome.interrupted and outcome.done == 0
    assert submitted == []
    assert Store(tmp_path / "out").done() == set()


def test_the_disk_estimate_checked_before_a_start_is_above_what_the_results_take(campaign_file,
                                                                                reference_run):
    from ruvifist_hil.campaign.spec import load_campaign
    from ruvifist_hil.campaign.store import estimate_bytes

    used = sum(p.stat().st_size for p in reference_run.rglob("*") if p.is_file()
               and "report" not in p.parts and "cases" not in p.parts)
    assert used <= estimate_bytes(load_campaign(campaign_file)) <= 4 * used
