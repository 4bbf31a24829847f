"""`ruvifist-hil sweep` refusing what cannot work, at once and without leaving a folder behind
(operator trial 7)."""
from __future__ import annotations

import socket

from ruvifist_hil import cli
from ruvifist_hil.campaign import engine

CAMPAIGN = "missions: [straight]\nfactors: {current_speed_mps: [0.0, 0.1]}\n"


def test_a_scheduler_where_nothing_listens_is_status_1_naming_it_and_leaves_no_folder(tmp_path, capsys):
    """Dask's connect retried a refused connection for 10 s and said only 'Timed out'; the
    folder it left (campaign.json, no row) then refused the same command without --resume."""
    camp = tmp_path / "c.yaml"
    camp.write_text(CAMPAIGN)
    with socket.socket() as s:  # bound, not listening: a refused connection, an ephemeral port
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
        assert cli.main(["sweep", str(camp), "--out", str(tmp_path / "out"), "--scheduler", address]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f"cannot reach the Dask scheduler {address}" in err[0] and "Connection refused" in err[0]
    assert not (tmp_path / "out").exists()


def test_more_local_workers_than_cores_is_refused_before_any_start(tmp_path, capsys):
    """--workers 64 on 2 cores spent 9 minutes starting workers, then failed with 'cannot reach
    the Dask scheduler None'."""
    camp = tmp_path / "c.yaml"
    camp.write_text(CAMPAIGN)
    n = engine.local_workers() + 1
    assert cli.main(["sweep", str(camp), "--out", str(tmp_path / "out"), "--workers", str(n)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"--workers {n}: more than the {n - 1} cores" in err and "\n" not in err
    assert not (tmp_path / "out").exists()
