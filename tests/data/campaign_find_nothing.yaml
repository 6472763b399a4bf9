# Look for the valve and give up after a second: find_valve's own "not found", for the judge's tests.
schema_version: 1
name: find_nothing
description: Scan for the valve for one second, then give up.
world: ../../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 30 s
blackboard:
  valve: {type: valve_estimate, doc: the valve as perception last confirmed it (odometry frame)}
tree:
  skill: {find_valve: , name: look, params: {budget: 1 s}}
