# The final test of thesis ch. 9.2 (table 9.1) on the manufactured pulleys: loading steps,
# then, after re-tensioning, the maximum load applied directly.
name: thesis ch. 9 final test
pulley: final
hold_s: 1.0
ramp_s: 0.3
rest_s: 1.2
tests:
  - preload_kg: 0.0
    loads_kg: [3.8, 8.2, 12.9, 17.0, 23.7, 28.3]
  - preload_kg: 25.0
    loads_kg: [28.1]
