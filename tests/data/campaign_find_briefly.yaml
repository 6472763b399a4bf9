# Look for the valve with a budget too short to find it: a skill that times out, for the judge's tests.
schema_version: 1
name: find_briefly
description: Scan for the valve for at most one second.
world: ../../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 30 s
blackboard:
  valve: {type: valve_estimate, doc: the valve as perception last confirmed it (odometry frame)}
tree:
  skill: {find_valve: , name: find, budget: 1 s}
