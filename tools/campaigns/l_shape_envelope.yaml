# A newcomer's campaign: over which ocean currents does the L-shape still fly, when the vehicle
# is not exactly the one in sim/vehicle.yaml? (docs/campaigns.md)
#
#   ruvifist-hil sweep tools/campaigns/l_shape_envelope.yaml --out out/l_shape_envelope
#
# 7 current speeds x 12 directions x 3 vehicles drawn at random = 252 cases; the report
# (out/l_shape_envelope/report/report.html) shows the envelope as a polar map.
name: l_shape_envelope
missions: [l_shape]
samples: 3              # vehicles drawn per current
t_max_s: 150            # the L-shape takes 47 s without current, 130 s against 0.2 m/s
seed: 2026
factors:
  # the current: speed, and the direction it flows towards (clockwise from north)
  current_speed_mps: [0.0, 0.1, 0.15, 0.18, 0.2, 0.22, 0.25]
  current_direction_deg: [0, 30, 60, 90, 120, 150, 180, 210, 240, 270, 300, 330]
  # vehicle uncertainty, as factors on the vehicle YAML (1 = as in the file)
  mass: {normal: [1.0, 0.05]}
  inertia: {uniform: [0.8, 1.2]}
  added_mass: {uniform: [0.5, 2.0]}
  damping_linear: {uniform: [0.8, 1.2]}
  damping_quadratic: {uniform: [0.8, 1.2]}
  weight: {normal: [1.0, 0.002]}   # +-1.8 N of the 12.2 N net buoyancy (1 sd)
success:
  completed: true
  max_cross_track_m: 2.0
