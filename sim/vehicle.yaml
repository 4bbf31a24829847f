# RUVIFIST, survey shape: thesis table 2.2 (rigid body, added mass, damping), (2.52) (thrust
# configuration), Blue Robotics T200 data (thrusters). SI units; every value names its unit.
# Frames: body FRD with origin CO, NED world (Fossen 2021).
name: RUVIFIST (survey shape)

rigid_body:
  mass_kg: 90.0
  weight_n: 882.9            # W = m g
  buoyancy_n: 895.1          # B = rho g V; B - W = 12.2 N upward
  # Inertia about the body origin CO, as in M_RB (2.19).
  inertia_kg_m2:
    Ix: 3.85
    Iy: 20.95
    Iz: 23.51
    Ixy: 0.0
    Ixz: 0.0
    Iyz: 0.0
  center_of_gravity_m: [0.0, 0.0, 0.0]    # r_G in body axes from CO
  center_of_buoyancy_m: [0.0, 0.0, 0.0]   # r_B in body axes from CO

# Magnitudes |X_u̇| ... of M_A = -diag{X_u̇, Y_v̇, Z_ẇ, K_ṗ, M_q̇, N_ṙ} (2.30):
# kg for the linear DOFs, kg m^2 for the rotational ones.
added_mass: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]

damping:
  # |X_u| |Y_v| |Z_w| (N s/m) and |K_p| |M_q| |N_r| (N m s/rad), (2.32)
  linear: [13.10, 24.60, 653.80, 55.30, 418.40, 29.40]
  # |X_u|u|| ... (N s^2/m^2) and |K_p|p|| ... (N m s^2/rad^2)
  quadratic: [130.76, 245.90, 6537.90, 553.30, 4184.20, 294.20]

# Thrust configuration matrix T (2.52): tau = T F, rows X Y Z K M N, columns thrusters 1..8.
# Thrusters 3 and 4 push backwards for a positive command; 5..8 are vertical.
thrust_configuration:
  - [1.0,  1.0, -1.0, -1.0,  0.0, 0.0,  0.0, 0.0]
  - [0.0,  0.0,  0.0,  0.0,  0.0, 0.0,  0.0, 0.0]
  - [0.0,  0.0,  0.0,  0.0,  1.0, 1.0,  1.0, 1.0]
  - [0.0,  0.0,  0.0,  0.0, -0.3, 0.3,  0.0, 0.0]
  - [0.0,  0.0,  0.0,  0.0,  0.0, 0.0, -0.8, 0.8]
  - [0.4, -0.4,  0.4, -0.4,  0.0, 0.0,  0.0, 0.0]

thrusters:
  model: Blue Robotics T200 with Basic ESC
  # Body positions of thrusters 1..8 (m), consistent with the moment rows of (2.52) (checked on
  # load: column j = [f_j; r_j x f_j], (2.50)). (2.52) fixes y of 1-4, x and y of 5-8; it leaves
  # x of 1-4 and z of all free (thrust along x at z = 0 has no pitch moment): x = +-0.3 m, z = 0
  # are modelling choices. A thruster whose propeller leaves the water loses its thrust linearly
  # over its propeller diameter (T200: 76 mm), see sim/surface.py.
  positions_m:
    - [ 0.3, -0.4, 0.0]
    - [ 0.3,  0.4, 0.0]
    - [-0.3,  0.4, 0.0]
    - [-0.3, -0.4, 0.0]
    - [ 0.0, -0.3, 0.0]
    - [ 0.0,  0.3, 0.0]
    - [ 0.8,  0.0, 0.0]
    - [-0.8,  0.0, 0.0]
  propeller_radius_m: 0.038
  # Relative to this file, or the name of a file shipped in sim/data/.
  performance_table: t200_performance.csv
  supply_voltage_v: 16.0
  # No published time constant: ~0.1 s measured input latency, first-order lag
  # as used by other T200 sims (shared/data/t200_notes.md). Identify on the bench.
  dead_time_s: 0.10
  time_constant_s: 0.15

# The free surface (z = 0 NED) and the sea floor, sim/surface.py and docs/plant.md.
# The thesis gives no hull drawing. The box spans the pitch thrusters 7/8 (x = +-0.8 m in
# (2.52)), takes a 0.40 m beam, and the height that makes rho g V = B (895.1 N at rho = 1000,
# g = W/m = 9.81: V = 0.09124 m³). Its centre is the centre of buoyancy. These are modelling
# choices to revise against the CAD; the submerged model does not depend on them.
hull:
  length_m: 1.60
  beam_m: 0.40
  height_m: 0.1426
  center_m: [0.0, 0.0, 0.0]
  strips: [16, 8]             # columns along x and y for the waterline integration

water:
  density_kg_m3: 1000.0
  bottom_depth_m: null        # metres below the surface; null: no sea floor (SIM_BOTTOM_M too)
  bottom_contact:             # at the eight hull corners
    stiffness_n_m: 40000.0    # all four bottom corners together; 12 N of buoyancy: 0.3 mm
    damping_ratio: 1.0        # critical: no bounce
    friction_coefficient: 0.5
    slip_speed_m_s: 0.02      # Coulomb friction regularised below this sliding speed

sensors:
  gps_antenna_m: [0.0, 0.0, -0.25]   # on a mast 0.18 m above the deck: a fix only when above water
