# The ceremonial first pitch (thesis 0.7): the robot throws the baseball it holds in its right
# hand, by key-frame motion at the thesis's release figures (4.8 m/s, 40 deg up, straight ahead).
# The automatic way is a parameter away: set `method` to srm (the thesis threw it at 4.9 m/s and
# 60 deg that way). result.json gets a `throw` block with the release
# measured by the simulator. Check it with: hubo-drc validate missions/first_pitch.yaml
schema_version: 1
name: first_pitch
description: Throw the held baseball through the six stages of the thesis's first pitch.
world: ../sim_worlds/worlds/pitch.yaml
tick_hz: 20
budget: 1 min
parameters:
  method:
    type: choice
    choices: [keyframe, srm]
    value: keyframe
    doc: keyframe (key poses and the velocity line) or srm (the line found in the sparse reachable map)
  speed: {type: float, unit: m/s, value: 4.8, min: 0.5, max: 8, doc: release speed}
  elevation: {type: float, unit: deg, value: 40, min: -10, max: 80, doc: release direction above the horizontal}
  direction: {type: float, unit: deg, value: 0, min: -45, max: 45, doc: "release direction from straight ahead, left positive"}
tree:
  skill:
    throw:
    name: first_pitch
    params: {method: $method, speed: $speed, elevation: $elevation, direction: $direction}
