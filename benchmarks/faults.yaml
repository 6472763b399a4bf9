# The fault campaign's faults (`python -m benchmarks.bench_faults`), laid on every world by
# `hubo-drc campaign --faults`: a lossy CAN bus (1 % of frames dropped, 0.1 % corrupted, both
# buses) and a 40 N push on the torso for 0.2 s when the turn starts, the hand on the valve
# (`turn` in the wheel mission, `push_down` in the lever mission: each mission has one of them).
bus:
  drop_rate: 0.01
  corrupt_rate: 0.001
disturbances:
  - {at_node: turn, body: Body_Torso, force_n: [40.0, 0.0, 0.0], duration_s: 0.2}
  - {at_node: push_down, body: Body_Torso, force_n: [40.0, 0.0, 0.0], duration_s: 0.2}
