# The three dry tests of thesis ch. 7.1 (tables 7.1-7.4) on the beta pulley.
name: thesis ch. 7 dry tests
pulley: beta
hold_s: 1.0
ramp_s: 0.3
rest_s: 1.2
tests:
  - preload_kg: 6.0
    slip_loss_per_kg: 0.0122
    loads_kg: [4.5, 9.5, 14.0, 18.5, 23.0, 28.0]
  - preload_kg: 11.8
    slip_loss_per_kg: 0.0123
    loads_kg: [4.2, 8.5, 14.0, 18.0, 23.0, 29.0]
  - preload_kg: 14.2
    slip_loss_per_kg: 0.0052
    loads_kg: [3.9, 8.9, 13.3, 18.0, 23.0, 27.5]
