"""``ruvifist-hil demo``: the main job of the README's first command.

By default the full HIL demo (:mod:`ruvifist_hil.hil_demo`): sim and controller processes on
loopback, a ground station uploading and flying the S-path mission. ``--open-loop`` runs the
plant alone under a scripted sequence of ESC commands (dive, surge, turn, stop) through the full
ESC chain (dead time, T200 table, lag), printed as a table and written as CSV and a PNG plot.
"""
from __future__ import annotations

import argparse
import csv
import signal
import sys
from pathlib import Path

import numpy as np

from ruvifist_hil.mission import plans as missions
from ruvifist_hil.commands.options import simulated_seconds

#: (start time s, label, eight ESC commands in µs); thrusters 3 and 4 push backwards.
SCRIPT = [
    (0.0, "dive", [1500, 1500, 1500, 1500, 1640, 1640, 1640, 1640]),
    (5.0, "surge", [1700, 1700, 1300, 1300, 1557, 1557, 1557, 1557]),
    (25.0, "turn right", [1700, 1580, 1420, 1300, 1557, 1557, 1557, 1557]),
    (40.0, "surge", [1700, 1700, 1300, 1300, 1557, 1557, 1557, 1557]),
    (55.0, "stop", [1500] * 8),
]
DURATION_S = 70.0




def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("demo", help="full HIL demo on loopback (sim + controller + ground station)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--mission", type=missions.resolve, default="s_path",
                   help="QGC .plan or QGC WPL 110 file, or a packaged mission: "
                        f"{', '.join(missions.NAMES)} (default s_path)")
    p.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--gcs", action="append", default=[], metavar="URL",
                   help="also serve this ground-station link (e.g. udpout:127.0.0.1:14550 for QGC)")
    p.add_argument("--t-max", type=simulated_seconds, default=None, metavar="S",
                   help="stop (exit 1, saying which waypoint and how far is left) when the mission has not "
                        "completed after this many simulated s (default: from the mission, the transit to "
                        "its first waypoint included, at most 3600 s)")
    p.add_argument("--open-loop", action="store_true", help="plant only, scripted ESC commands")
    p.add_argument("--vehicle", type=Path, default=None, help="vehicle YAML for --open-loop")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ruvifist_hil.commands.outputs import writable_dir

    why = writable_dir(args.out)
    if why:
        print(f"ruvifist-hil demo: --out: {why}", file=sys.stderr)
        return 2
    if args.open_loop:
        return run_open_loop(args)

    from ruvifist_hil.hil_demo import DemoError, DemoInputError, run_demo
    from ruvifist_hil.mission.files import MissionFileError

    live = sys.stdout.isatty()
    last = [0.0]

    def progress(text: str) -> None:
        import time

        if live:
            print("\r" + text, end="", flush=True)
        elif time.monotonic() - last[0] >= 2.0:
            last[0] = time.monotonic()
            print(text, flush=True)

    from ruvifist_hil.mission import sanity
    from ruvifist_hil.mission.files import load_plan
    from ruvifist_hil.mission.geo import DEFAULT_HOME

    try:  # the sim refuses such a mission or rally point at upload (default MIS_MAX_DIST_M): said before starting it
        plan = load_plan(args.mission)
    except MissionFileError as exc:
        print(f"ruvifist-hil demo: {exc}", file=sys.stderr)
        return 2
    if (refused := sanity.plan_refusal(plan.mission, plan.rally, plan.home or DEFAULT_HOME)) is not None:
        print(f"ruvifist-hil demo: {args.mission}: {refused}", file=sys.stderr)
        return 2
    mode = "real time" if args.realtime else "lockstep"
    print(f"HIL demo ({mode}): sim and controller on loopback, mission {args.mission}", flush=True)
    try:
        result = run_demo(args.mission, args.out, realtime=args.realtime, gcs_urls=tuple(args.gcs),
                          t_max_s=args.t_max, progress=progress)
    except (DemoInputError, MissionFileError) as exc:
        print(f"\nruvifist-hil demo: {exc}", file=sys.stderr)
        return 2
    except (DemoError, OSError) as exc:
        print(f"\nruvifist-hil demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP (ruvifist_hil.signals)
        print(f"\nruvifist-hil demo: interrupted ({exc or 'SIGINT'}): sim and controller stopped, "
              f"what was flown is in {args.out}", file=sys.stderr)
        return 128 + getattr(exc, "signum", signal.SIGINT)  # (as cli.main returns from signals.received())
    if live:
        print()
    print(f"mission {'completed' if result.completed else 'NOT completed'}: {result.reason}")
    m = result.metrics
    reached = len(result.metrics.get("waypoints_reached", ())) or len(result.reached)
    print(f"  {'waypoints reached':<24} {reached} of {m.get('waypoints', '?')}")
    for key in ("duration_s", "max_cross_track_m", "rms_cross_track_m", "max_depth_error_m",
                "max_depth_error_steady_m", "energy_wh", "steps", "steps_per_s", "hil_wall_s"):
        value = m.get(key)
        if isinstance(value, bool) or value is None:
            continue
        print(f"  {key:<24} {value:d}" if isinstance(value, int) else f"  {key:<24} {value:.4g}")
    print(f"outputs in {result.out_dir}: run.csv, *.png, metrics.json, demo.tlog")
    return 0 if result.completed else 1


def run_open_loop(args: argparse.Namespace) -> int:
    import sim
    from sim.kinematics import euler_from_quat

    try:
        vehicle = sim.load_vehicle(args.vehicle)
    except sim.VehicleConfigError as exc:
        print(f"ruvifist-hil demo: {exc}", file=sys.stderr)
        return 2
    plant = sim.Plant(vehicle, dt=0.01)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    print(f"RUVIFIST open-loop demo: {vehicle.name}, {vehicle.voltage_v:g} V, dt = {plant.dt} s")
    print(f"{'t s':>6} {'phase':<11} {'N m':>7} {'E m':>7} {'depth m':>8} {'yaw deg':>8} {'u m/s':>6} {'I A':>6}")
    script = list(SCRIPT)
    phase = ""
    for k in range(int(DURATION_S / plant.dt) + 1):
        t = plant.t
        while script and t >= script[0][0] - 1e-9:
            _, phase, pwm = script.pop(0)
            plant.set_pwm(pwm)
        x = plant.x
        phi, theta, psi = euler_from_quat(x[3:7])
        current = float(plant.current_a.sum())
        rows.append([t, *x, np.degrees(phi), np.degrees(theta), np.degrees(psi), *plant.pwm_us,
                     *plant.thrust_n, current])
        if k % 500 == 0:
            print(f"{t:6.1f} {phase:<11} {x[0]:7.2f} {x[1]:7.2f} {x[2]:8.3f} {np.degrees(psi):8.1f} "
                  f"{x[7]:6.3f} {current:6.1f}")
        plant.step()
    header = (["t_s", "north_m", "east_m", "down_m", "q0", "q1", "q2", "q3", "u_mps", "v_mps", "w_mps",
               "p_radps", "q_radps", "r_radps", "roll_deg", "pitch_deg", "yaw_deg"]
              + [f"pwm{i}_us" for i in range(1, 9)] + [f"thrust{i}_n" for i in range(1, 9)] + ["current_a"])
    with (out / "open_loop.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(np.round(rows, 6).tolist())
    _plot(np.array(rows), out / "open_loop.png")
    print(f"wrote {out / 'open_loop.csv'} and {out / 'open_loop.png'}")
    return 0


def _plot(data: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = data[:, 0]
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    ax[0, 0].plot(data[:, 2], data[:, 1])
    ax[0, 0].set(xlabel="east (m)", ylabel="north (m)", title="path (NED, top view)", aspect="equal")
    ax[0, 1].plot(t, data[:, 3])
    ax[0, 1].invert_yaxis()
    ax[0, 1].set(xlabel="t (s)", ylabel="depth (m)", title="depth")
    ax[1, 0].plot(t, data[:, 16], label="yaw")
    ax[1, 0].plot(t, data[:, 8] * 100, label="surge speed (cm/s)")
    ax[1, 0].legend()
    ax[1, 0].set(xlabel="t (s)", title="yaw (deg) and surge speed")
    for i in range(8):
        ax[1, 1].plot(t, data[:, 25 + i], label=f"T{i + 1}")
    ax[1, 1].legend(ncol=4, fontsize=7)
    ax[1, 1].set(xlabel="t (s)", ylabel="thrust (N)", title="thruster forces (after dead time and lag)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
