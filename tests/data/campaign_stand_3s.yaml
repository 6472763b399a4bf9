# Stand for three seconds: a world that is still running a few seconds after it starts, for the
# campaign test that interrupts one (a Ctrl-C must find the second world under way).
schema_version: 1
name: campaign_stand_3s
description: Stand still for three seconds, held by the supervisor.
world: ../../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 30 s
tree:
  action: {wait: , name: stand_still, params: {duration: 3 s}}
