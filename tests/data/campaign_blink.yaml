# Stand for a moment: the shortest run of the whole stack, for the campaign tests.
schema_version: 1
name: campaign_blink
description: Stand still for a fifth of a second, held by the supervisor.
world: ../../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 30 s
tree:
  action: {wait: , name: stand_still, params: {duration: 0.2 s}}
