# Pulley bench rig (thesis ch. 6-9). Lengths in mm, masses in kg, angles in deg, modulus in GPa:
# the lab's units. ruvifist_hil.bench.geometry converts them to SI once, on load.
geometry:
  disturbance_arm_mm: 115        # bd: load cell lever arm about the joint axis (fig. 7.3)
  rope_arm_mm: 45                # bc: lever arm of the rope force Fc (fig. 7.3)
  fork_length_mm: 230            # a: fork length (7.16)
  centre_distance_mm: 570        # l: pulley centre-to-centre distance (6.3)
  pulley_outer_diameter_mm: 100  # D (6.5)
  rope_diameter_mm: 4            # d (table 6.1)
  groove_depth_factor: 1.75      # h = 1.75 d, chosen within 1.5d..2d (6.1)
  groove_radius_factor: 1.05     # r = 1.05 d/2 (6.2)
  rope_length_factor: 2.5        # L0 approx = 2.5 (Ll/2 + 2 L_alpha) (7.11)
  encoder_rest_reading_deg: 0.272  # opening the encoder shows with no load (tables 7.1-9.1)
rope:
  elastic_modulus_gpa: 33.45     # Dyneema SK78 datasheet (table 6.1)
  safe_working_load_kg: 600
  breaking_load_kg: 1500
ratchet:
  design_load_kg: 40             # (8.1)
  tooth_radius_mm: 33.61         # rD (8.2)
  pawl_tooth_arm_mm: 10.09       # bD (8.4)
  pawl_housing_arm_mm: 10.07     # bL (8.4)
  teeth: 20
standard_gravity_m_s2: 9.81      # the thesis converts kg to N with 9.81
