# Play a BVH motion-capture clip on the arms (thesis 0.7.2), balanced and free of self-collision.
# `hubo-drc mocap FILE.bvh` runs this mission with FILE as the clip. The clip shipped,
# mocap/wave.bvh, was made with bvhio by `python -m mocap.make_wave`.
schema_version: 1
name: mocap
description: Play a motion-capture clip on the arms through the supervisor, the feet planted.
world: ../sim_worlds/worlds/open_floor.yaml
tick_hz: 20
budget: 2 min
parameters:
  clip: {type: str, value: mocap/wave.bvh, doc: "the BVH file (relative to the repository, or absolute)"}
tree:
  skill:
    play_mocap:
    name: play_clip
    params: {clip: $clip}
