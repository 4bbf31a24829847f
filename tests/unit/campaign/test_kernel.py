"""The batch kernel flies a case exactly as the offline runner does: the same floats, to the bit."""
from __future__ import annotations

import numpy as np

from ruvifist_hil.campaign import batch, cases, single, worker
from ruvifist_hil.campaign.setup import setup_case
from ruvifist_hil.campaign.spec import loads_campaign
from ruvifist_hil.mission import plans
from ruvifist_hil.mission.files import load_mission_with_home
from ruvifist_hil.offline import run_offline

MIXED = """\
missions: [straight]
samples: 3
seed: 11
factors:
  current_speed_mps: {uniform: [0.0, 0.25]}
  current_direction_deg: {uniform: [0, 360]}
  current_down_mps: {uniform: [-0.01, 0.01]}
  inertia: {uniform: [0.9, 1.1]}
  cg_z_m: {uniform: [0.0, 0.01]}
  fault_thruster: {choice: [0, 2]}
  fault_gain: 0.5
  supply_voltage_v: {uniform: [12, 16]}
  los_lookahead_m: {uniform: [0.8, 1.5]}
"""


def _comparable(metrics):
    m = dict(metrics)
    m["wall_s"] = m["real_time_factor"] = None  # the only machine-dependent values
    return m


def test_batch_equals_the_per_case_loop_for_perturbed_cases():
    c = loads_campaign(MIXED)
    setups = [setup_case(c, k) for k in cases.all_cases(c)]
    flown = batch.fly_setups(setups, single.DT)
    for s, (metrics, failure) in zip(setups, flown):
        result, failure_ref = single.run_case(s)
        assert failure == failure_ref
        assert metrics == _comparable(result.metrics)


def test_a_nominal_case_equals_run_offline_exactly():
    """No factor: the campaign's numbers are those of `ruvifist-hil run --mission straight`."""
    c = loads_campaign("missions: [straight]\nfactors: {current_speed_mps: 0.1, current_direction_deg: 90}\n")
    s = setup_case(c, cases.case(c, 0))
    (metrics, failure), = batch.fly_setups([s], single.DT)
    items, home = load_mission_with_home(plans.packaged("straight"))
    ref = run_offline(items, home, current_ned=s.current_ned)
    assert failure is None and metrics["completed"]
    assert metrics == _comparable(ref.metrics)
    reference, _ = single.run_case(s)
    assert np.array_equal(reference.record, ref.record)


def test_a_diverging_case_is_a_row_with_its_reason_and_the_others_fly_on():
    # 1000 x the weight on a 0.09 kg hull without added mass: no step size integrates that
    c = loads_campaign("missions: [straight]\nfactors:\n  weight: [1.0, 1000.0, 1.0]\n"
                       "  mass: 0.001\n  added_mass: 0.0\n")
    rows = worker.run_chunk(c.to_json(), [0, 1, 2])
    assert [r["case_id"] for r in rows] == ["c000000", "c000001", "c000002"]
    assert rows[0]["success"] and rows[2]["success"]
    assert not rows[1]["success"] and not rows[1]["completed"]
    assert rows[1]["failure_reason"].startswith("diverged at t = ")
    # the reference loop says the same
    assert worker.run_chunk(c.to_json(), [0, 1, 2], engine="single") == rows


def test_a_case_that_makes_no_vehicle_is_a_row_with_its_reason():
    c = loads_campaign("missions: [straight]\nfactors:\n  mass: {normal: [1.0, 0.01]}\n  inertia: [1.0]\n")
    bad = loads_campaign("missions: [straight]\nfactors:\n  cg_z_m: [0.0, 1.0]\n  mass: 0.001\n  inertia: 0.001\n")
    rows = worker.run_chunk(bad.to_json(), [0, 1])
    assert rows[0]["success"]
    assert rows[1]["failure_reason"].startswith("invalid case: invalid vehicle: M_RB (2.19) is not positive definite")
    assert worker.run_chunk(c.to_json(), [0])[0]["success"]


def test_every_metric_of_a_run_is_a_column_of_the_results_table():
    """A metric added to metrics_of must be added to rows.METRIC_COLUMNS (or said to be none)."""
    from ruvifist_hil.campaign import rows

    c = loads_campaign("missions: [straight]\n")
    s = setup_case(c, cases.case(c, 0))
    (metrics, _), = batch.fly_setups([s], single.DT)
    assert set(metrics) == set(rows.METRIC_COLUMNS) | set(rows.NOT_COLUMNS)
    row = rows.row(c, s.case, metrics, None)
    assert list(row) == rows.columns(c)


def test_the_plants_sparse_derivative_is_the_dense_one_to_the_bit():
    """RUVIFIST's T, M_A and M⁻¹ are mostly zeros: sim.fast skips those products (P_SPARSE). The
    campaign's rows equal run_offline's either way; this checks that the skipped terms change no
    bit of the derivative against the dense loops, on random states with zeros and -0.0 in them."""
    import sim
    from sim import fast

    vehicle = sim.load_vehicle()
    faulted = vehicle.with_changes(tcm=vehicle.tcm * np.array([1, 0.5, 1, 1, 1, 1, 0.25, 1]))
    rng = np.random.default_rng(3)
    for v in (vehicle, faulted):
        p = fast.pack(v, rng.uniform(-0.3, 0.3, 3))
        assert p[fast.P_SPARSE] == 1.0
        dense = p.copy()
        dense[fast.P_SPARSE] = 0.0
        for k in range(500):
            x = np.concatenate([rng.uniform(-5, 5, 3) + [0, 0, 20], rng.normal(size=4),
                                rng.uniform(-2, 2, 6), rng.uniform(-40, 50, 8)])
            x[3:7] /= np.linalg.norm(x[3:7])
            x[7 + k % 6], x[13 + k % 8] = 0.0, -0.0
            forces = rng.uniform(-40, 50, 8)
            a, b = np.zeros(fast.WORK_COLS), np.zeros(fast.WORK_COLS)
            fast.derivative_submerged(x, forces, p, a)
            fast.derivative_submerged(x, forces, dense, b)
            assert a[:fast.N_FULL].tobytes() == b[:fast.N_FULL].tobytes()
    off_centre = vehicle.with_changes(r_g=np.array([0.0, 0.0, 0.01]))
    assert fast.pack(off_centre)[fast.P_SPARSE] == 0.0  # M⁻¹ not diagonal: the dense loops


def test_the_kernels_current_lookup_is_np_interp_to_the_bit():
    """The kernel turns each thrust into its current as it flies (t200.current_for_thrust_a is
    np.interp of two branches): numpy's search with a guess, step for step, because where a
    branch is not monotone (12 V) np.interp's answer depends on the element before."""
    import sim

    t200 = sim.load_vehicle().t200
    rng = np.random.default_rng(5)
    for voltage in (12.0, 14.0, 16.0):
        fwd_thrust, fwd_current, rev_thrust, rev_current = t200.current_branches(voltage)
        for xp, fp in ((fwd_thrust, fwd_current), (rev_thrust, rev_current)):
            xs = np.concatenate([rng.uniform(-5, 1.1 * xp.max(), 3000), rng.choice(xp, 500),
                                 np.cumsum(rng.normal(0, 0.3, 3000)) % (1.2 * xp.max())])
            xs[::97], xs[5::101], xs[7::103] = np.nan, 0.0, -0.0
            out, j = np.empty_like(xs), 0
            for i, x in enumerate(xs):
                out[i], j = batch._interp(x, xp, fp, len(xp), 0.0, j)
            assert out.tobytes() == np.interp(xs, xp, fp, left=0.0).tobytes()
