# Stand for eight seconds: a world still running well after it starts, for the campaign test
# that interrupts one (a Ctrl-C must find the second world under way, on a loaded machine too).
schema_version: 1
name: campaign_stand_8s
description: Stand still for eight seconds, held by the supervisor.
world: ../../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 30 s
tree:
  action: {wait: , name: stand_still, params: {duration: 8 s}}
