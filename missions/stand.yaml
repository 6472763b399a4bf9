# Stand still in the home posture for a while: the smallest mission that runs the whole stack
# (physics, boards, CAN buses, hubo-daemon, supervisor, camera and perception, the executive).
schema_version: 1
name: stand
description: Stand in the home posture, held by the supervisor, and report.
world: ../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 2 min
parameters:
  duration: {type: float, unit: s, value: 10, min: 0.1, max: 3600, doc: how long to stand}
tree:
  action: {wait: , name: stand_still, params: {duration: $duration}}
