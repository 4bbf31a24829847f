"""The free surface and the sea floor (sim/surface.py, compiled in sim/fast.py).

Checked against linear hydrostatics of the box hull (draft, heave/pitch/roll periods), energy
(nothing is gained at the waterline or on the bottom), continuity of force through the
waterline, and bit-for-bit identity with the ch. 2 model when fully submerged.
"""
import numpy as np
import pytest

import sim
from sim import dynamics, fast, surface
from sim.kinematics import quat_from_euler, rotation


def at(z, phi=0.0, theta=0.0, psi=0.0, nu=(0, 0, 0, 0, 0, 0)):
    return np.array([0.0, 0.0, z, *quat_from_euler(phi, theta, psi), *nu])


def undamped(vehicle, added_mass=True):
    changes = dict(D_lin=np.zeros(6), D_quad=np.zeros(6))
    if not added_mass:
        changes["M_A"] = np.zeros((6, 6))
    return vehicle.with_changes(**changes)


def period(t, signal):
    """Mean period from the upward zero crossings of ``signal`` (linear interpolation)."""
    s = signal - signal.mean()
    k = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    times = t[k] - s[k] * (t[k + 1] - t[k]) / (s[k + 1] - s[k])
    assert len(times) >= 4, "fewer than four oscillations"
    return float(np.diff(times).mean())


def run_direct(vehicle, x0, t_end, dt=0.001, forces=np.zeros(8)):
    """Integrate under constant thruster forces, every step recorded."""
    buf = fast.new_buffer(fast.pack(vehicle, lag=False), np.zeros(2), 0, dt, direct=True)
    x = buf[fast.O_X:fast.O_X + fast.N_FULL]
    x[:13], x[13:] = x0, forces
    rows = [x[:13].copy()]
    for _ in range(int(round(t_end / dt))):
        assert fast.advance(buf, 1) == 0
        rows.append(x[:13].copy())
    return np.arange(len(rows)) * dt, np.array(rows)


# ------------------------------------------------------------------ statics
def test_equilibrium_draft_is_where_the_wet_box_displaces_the_weight(ruvifist):
    hull = ruvifist.hull
    z = surface.floating_draft(ruvifist)
    wet = hull.height_m * ruvifist.W / ruvifist.B
    assert z == pytest.approx(wet - hull.height_m / 2, abs=1e-12)
    assert z == pytest.approx(0.0694, abs=1e-4)  # freeboard 1.9 mm: RUVIFIST floats awash
    d = dynamics.derivative(at(z), np.zeros(8), ruvifist)
    assert np.abs(d[7:13]).max() < 1e-12  # in equilibrium
    # and it is the floating state the plant starts in
    assert sim.Plant(ruvifist).x[2] == pytest.approx(z, abs=1e-15)


def test_idle_vehicle_released_at_2_m_ends_afloat_at_its_draft(ruvifist):
    plant = sim.Plant(ruvifist, x0=at(2.0))
    plant.step(25_000)  # 250 s: rises at 0.016 m/s, then settles
    assert plant.x[2] == pytest.approx(surface.floating_draft(ruvifist), abs=1e-3)
    assert abs(plant.x[9]) < 1e-3
    roll, pitch, _ = sim.kinematics.euler_from_quat(plant.x[3:7])
    assert abs(roll) < 1e-6 and abs(pitch) < 1e-6


def test_out_of_the_water_the_vehicle_falls_and_its_thrusters_push_nothing(ruvifist):
    x = at(-1.0)  # a metre in the air
    idle = dynamics.derivative(x, np.zeros(8), ruvifist)
    full = dynamics.derivative(x, np.full(8, 40.0), ruvifist)
    assert idle[9] == pytest.approx(ruvifist.g, rel=1e-12)  # free fall, no added mass or drag
    assert np.array_equal(idle, full)
    # a thruster with its hub at the surface has half its thrust
    z_half = -ruvifist.thruster_positions_m[6] @ rotation(quat_from_euler(0, 0.3, 0))[2]
    assert surface.thrust_factors(at(z_half, theta=0.3), ruvifist)[6] == pytest.approx(0.5, abs=1e-12)


def test_pressure_of_the_wet_hull_is_continuous_through_the_waterline(ruvifist):
    """No jump in force as the hull (or a propeller) crosses the surface at any attitude."""
    rng = np.random.default_rng(3)
    out = np.zeros(fast.WORK_COLS)
    p = fast.pack(ruvifist, lag=False)
    for _ in range(10):
        phi, theta = rng.uniform(-0.6, 0.6, 2)
        zs = np.linspace(-0.3, 1.0, 26001)  # 50 µm steps through every transition
        acc = np.empty((len(zs), 6))
        full = np.concatenate([at(0.0, phi, theta), np.full(8, 30.0)])
        for i, z in enumerate(zs):
            full[2] = z
            fast.derivative(full, np.zeros(8), p, out)
            acc[i] = out[7:13]
        # the stiffest slope is the heave spring ρ g A_wp / m ≈ 70 (m/s²)/m: 3.5 mm/s² per step
        assert np.abs(np.diff(acc, axis=0)).max() < 0.05


# ------------------------------------------------------------------ linear hydrostatics
def test_small_oscillations_have_the_periods_of_linear_hydrostatics(ruvifist):
    v = undamped(ruvifist)
    hull, z0 = v.hull, surface.floating_draft(v)
    beta = v.B / hull.volume_m3  # ρ g
    s = v.W / v.B  # wet fraction: scales M_A
    freeboard = hull.height_m * (1 - s)
    awp = hull.length_m * hull.beam_m
    i_long = hull.beam_m * hull.length_m ** 3 / 12
    i_trans = hull.length_m * hull.beam_m ** 3 / 12
    # GM = KB + BM - KG, C = W GM = ρ g I_wp - W freeboard / 2 (G at the box centre)
    expected = {
        "heave": 2 * np.pi * np.sqrt((v.m + s * v.M_A[2, 2]) / (beta * awp)),
        "pitch": 2 * np.pi * np.sqrt((v.I_o[1, 1] + s * v.M_A[4, 4]) / (beta * i_long - v.W * freeboard / 2)),
        "roll": 2 * np.pi * np.sqrt((v.I_o[0, 0] + s * v.M_A[3, 3]) / (beta * i_trans - v.W * freeboard / 2)),
    }
    # amplitudes small enough that the waterline stays on every column's sides
    cases = {"heave": (at(z0 + 5e-4), lambda x: x[:, 2]),
             "pitch": (at(z0, theta=np.radians(0.05)), lambda x: x[:, 5]),
             "roll": (at(z0, phi=np.radians(0.2)), lambda x: x[:, 4])}
    for name, (x0, signal) in cases.items():
        t, rows = run_direct(v, x0, 6.0)
        assert period(t, signal(rows)) == pytest.approx(expected[name], rel=0.01), name
    assert expected["heave"] == pytest.approx(0.754, abs=1e-3)  # the figures of docs/plant.md
    assert expected["pitch"] == pytest.approx(0.795, abs=1e-3)


# ------------------------------------------------------------------ energy
def energy(vehicle, x, bottom=None):
    """Kinetic + gravity + buoyancy (+ contact spring) energy; M_A must be zero (constant M)."""
    R = rotation(x[3:7])
    nu = x[7:13]
    kinetic = 0.5 * nu @ vehicle.M_RB @ nu
    z_g = x[2] + R[2] @ vehicle.r_g
    potential = -vehicle.W * z_g
    # buoyancy: each wet element of volume dV at depth d stores β dV d
    length, mid = surface.column_segments(x, vehicle)
    cols = vehicle.hull.columns()
    e = R[2]
    beta = vehicle.B / vehicle.hull.volume_m3
    d_mid = x[2] + cols[:, 0] * e[0] + cols[:, 1] * e[1] + mid * e[2]
    potential += beta * np.sum(cols[:, 2] * length * d_mid)
    if bottom is not None:
        k, _ = surface.contact_gains(vehicle)
        pen = surface.depth_of(x, vehicle.hull.corners()) - bottom
        potential += 0.5 * k * np.sum(np.clip(pen, 0, None) ** 2)
    return kinetic + potential


def energies(vehicle, rows, bottom=None):
    """``energy`` of every state of ``rows`` (n, 13) at once: the same terms, the wet length and
    midpoint of each column as ``surface.column_segments`` takes them, for all states together.
    Returns the energies and the depth of the deepest hull corner of each state."""
    e = np.array([rotation(x[3:7])[2] for x in rows])  # (n, 3): depth = z + e · r_body
    nu, z = rows[:, 7:13], rows[:, 2]
    kinetic = 0.5 * np.einsum("ni,ij,nj->n", nu, vehicle.M_RB, nu)
    potential = -vehicle.W * (z + e @ vehicle.r_g)
    hull, cols = vehicle.hull, vehicle.hull.columns()
    top, base = hull.center_m[2] - hull.height_m / 2, hull.center_m[2] + hull.height_m / 2
    d0 = z[:, None] + cols[:, 0] * e[:, :1] + cols[:, 1] * e[:, 1:2]  # (n, columns) at body z = 0
    e3 = e[:, 2:3]
    flat = np.abs(e3) < 1e-12  # columns horizontal: all in or all out
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.clip(np.where(flat, 0.0, -d0 / np.where(flat, 1.0, e3)), top, base)
    lo, hi = np.where(e3 > 0.0, zeta, top), np.where(e3 > 0.0, base, zeta)
    length = np.where(flat, np.where(d0 > 0.0, base - top, 0.0), hi - lo)
    mid = np.where(flat, 0.5 * (top + base), 0.5 * (lo + hi))
    beta = vehicle.B / hull.volume_m3
    potential += beta * np.sum(cols[:, 2] * length * (d0 + mid * e3), axis=1)
    corner_depth = z[:, None] + e @ hull.corners().T
    if bottom is not None:
        k, _ = surface.contact_gains(vehicle)
        potential += 0.5 * k * np.sum(np.clip(corner_depth - bottom, 0, None) ** 2, axis=1)
    total = kinetic + potential
    # the vectorised sums are energy()'s, state by state (a sample of the run)
    sample = slice(None, None, max(1, len(rows) // 40))
    assert np.allclose(total[sample], [energy(vehicle, x, bottom) for x in rows[sample]], rtol=1e-12, atol=1e-9)
    return total, corner_depth.max(axis=1)


def test_crossing_the_waterline_conserves_energy_without_damping(ruvifist):
    v = undamped(ruvifist, added_mass=False)
    x0 = at(-0.25, phi=0.3, theta=0.2, nu=(0.2, 0.1, 0.0, 0.3, -0.2, 0.1))  # dropped, tumbling
    t, rows = run_direct(v, x0, 4.0, dt=0.0005)
    e, _ = energies(v, rows)
    assert rows[:, 2].max() > 0.3 and rows[:, 2].min() < -0.2  # in and out of the water
    assert np.abs(e - e[0]).max() < 1e-4 * abs(v.W * 0.25)


def test_damping_and_the_bottom_never_add_energy(ruvifist):
    v = ruvifist.with_changes(M_A=np.zeros((6, 6)), bottom_depth_m=0.4)
    x0 = at(-0.2, phi=0.2, theta=-0.3, nu=(0.5, 0.0, 1.5, 0.0, 0.4, 0.2))  # falls, hits the floor
    t, rows = run_direct(v, x0, 5.0, dt=0.0005)
    e, corner_depth = energies(v, rows, bottom=0.4)
    assert corner_depth.max() > 0.4  # it did touch
    assert np.all(np.diff(e) < 1e-6)  # never gains (integration error only)


# ------------------------------------------------------------------ sea floor
def test_dive_into_a_5_m_bottom_ends_at_rest_on_it_without_bouncing(ruvifist):
    v = ruvifist.with_changes(bottom_depth_m=5.0)
    plant = sim.Plant(v, x0=at(4.0))
    plant.set_pwm([1500, 1500, 1500, 1500, 1700, 1700, 1700, 1700])  # push down
    lowest = []
    for _ in range(3000):  # 30 s
        plant.step()
        lowest.append(surface.depth_of(plant.x, v.hull.corners()).max())
    lowest = np.array(lowest)
    first = np.argmax(lowest > 5.0)
    assert first > 0, "never reached the bottom"
    assert lowest.max() < 5.0 + 0.01  # penetration under a centimetre
    assert lowest[first:].min() > 5.0 - 1e-3  # no bounce: it stays in contact
    assert abs(plant.x[9]) < 1e-3 and np.abs(plant.x[10:13]).max() < 1e-3  # at rest
    assert plant.on_bottom


# ------------------------------------------------------------------ the ch. 2 model is untouched
@pytest.mark.parametrize("depth, pwm_span", [(30.0, 400.0), (0.8, 40.0)])
def test_fully_submerged_runs_are_bit_for_bit_the_model_without_a_surface(ruvifist, depth, pwm_span):
    """Deep, and just under the surface (the surface-aware kernel, all wet), alike."""
    no_surface = ruvifist.with_changes(hull=None)
    runs = []
    for vehicle in (ruvifist, no_surface):
        plant = sim.Plant(vehicle, x0=at(depth, 0.1, -0.1, 1.0), current_ned=(0.1, -0.05, 0.0))
        rng = np.random.default_rng(11)
        rows = []
        for _ in range(100):
            plant.set_pwm(rng.uniform(1500 - pwm_span, 1500 + pwm_span, 8))
            plant.step(10)
            rows.append(plant.x.copy())
        runs.append(np.array(rows))
    assert all(surface.submerged(x, ruvifist) for x in runs[0])  # stayed under
    assert np.array_equal(runs[0], runs[1])


def test_compiled_surface_and_floor_equal_the_reference(ruvifist):
    """Random states through the waterline and onto a floor at 1 m: fast.py == surface.py."""
    from tests.unit.plant.test_fast_path import general_vehicle

    rng = np.random.default_rng(5)
    vehicle = general_vehicle(ruvifist).with_changes(bottom_depth_m=1.0)
    p = fast.pack(vehicle, (0.1, 0.0, 0.05), lag=False)
    out = np.zeros(fast.WORK_COLS)
    for _ in range(300):
        x = at(rng.uniform(-0.3, 1.2), *rng.uniform(-0.8, 0.8, 3), nu=rng.uniform(-1, 1, 6))
        forces = rng.uniform(-40, 50, 8)
        expected = dynamics.derivative(x, forces, vehicle, (0.1, 0.0, 0.05), bottom_depth_m=1.0)
        fast.derivative(np.concatenate([x, forces]), np.zeros(8), p, out)
        assert np.allclose(out[:13], expected, rtol=1e-11, atol=1e-11)
        assert fast.contact_rate(np.concatenate([x, forces]), p) == pytest.approx(
            surface.contact_rate(x, vehicle, 1.0), rel=1e-12)
