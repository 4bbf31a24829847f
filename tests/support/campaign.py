"""Shared campaign of the sweep tests: short missions, few cases (the tests must stay cheap)."""
from __future__ import annotations

import textwrap

import pytest

#: 3 current speeds x 8 Monte Carlo samples of the straight mission: 24 cases, ~0.5 s of
#: kernel time, long enough (per-case loop) that a kill lands while chunks are still being flown.
CAMPAIGN = textwrap.dedent("""\
    name: test_straight
    missions: [straight]
    samples: 8
    t_max_s: 40
    seed: 3
    factors:
      current_speed_mps: [0.0, 0.1, 0.2]
      current_direction_deg: {uniform: [0, 360]}
      mass: {normal: [1.0, 0.05]}
      damping_quadratic: {uniform: [0.8, 1.2]}
      fault_thruster: {choice: [0, 0, 0, 1]}
      fault_gain: 0.3
      yaw_kp: {uniform: [60, 100]}
    success:
      completed: true
      max_cross_track_m: 0.5
    """)


@pytest.fixture(scope="session")
def campaign_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("campaign") / "straight.yaml"
    path.write_text(CAMPAIGN)
    return path


@pytest.fixture(scope="session")
def cluster():
    """The sweep's own local cluster (engine.client_for: 2 single-threaded worker processes, the
    SIGINT preload), started once for the session: the tests reach it through --scheduler, as
    a lab's scheduler. The only cluster start-up of the tests (~3-8 s under load)."""
    from ruvifist_hil.campaign import engine

    client, c = engine.client_for(2, None)
    try:
        yield c
    finally:
        client.close()
        c.close()


def scale(cluster, n: int, timeout_s: float = 120.0) -> None:
    """Scale the session's cluster to ``n`` workers and wait until its scheduler has them."""
    import time

    from distributed import Client

    cluster.scale(n)
    deadline = time.monotonic() + timeout_s
    with Client(cluster.scheduler_address) as client:
        while len(client.scheduler_info()["workers"]) != n:
            assert time.monotonic() < deadline, f"the cluster did not reach {n} workers"
            time.sleep(0.05)


@pytest.fixture(scope="session")
def reference_run(campaign_file, cluster, tmp_path_factory):
    """The campaign flown by the batch kernel on 2 workers through --scheduler: its folder."""
    from ruvifist_hil import cli

    out = tmp_path_factory.mktemp("ref") / "out"
    assert cli.main(["sweep", str(campaign_file), "--out", str(out), "--scheduler",
                     cluster.scheduler_address, "--no-report"]) == 0
    return out
