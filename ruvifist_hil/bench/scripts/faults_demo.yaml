# One test with every kind of fault injected once; the logger must count each exactly.
name: fault injection demo
pulley: beta
hold_s: 0.8
ramp_s: 0.2
rest_s: 1.0
tests:
  - preload_kg: 10.0
    loads_kg: [5.0, 15.0, 25.0]
faults:
  - {at_s: 1.5, node: 1, kind: dropout, duration_s: 1.0}
  - {at_s: 2.0, node: 2, kind: counter_gap, frames: 3}
  - {at_s: 2.2, node: 3, kind: bad_checksum, frames: 2}
  - {at_s: 2.6, node: 4, kind: out_of_range, frames: 1}
  - {at_s: 3.0, node: 2, kind: wrong_dlc, frames: 2}
  - {at_s: 3.5, node: 4, kind: babbling, duration_s: 0.3, rate_hz: 2000}
