# The first pitch's key poses (thesis 0.7.4), underhand: the right arm swings forward past the hip
# with the elbow a little bent, so the release elevation is about the arm's angle in front of the
# vertical. Angles in rad; the format is described in motion/keyframes.py. The throw skill reaches
# the wind-up pose at rest (the supervisor's own trajectory generation), then streams the pitch:
# a quintic to the velocity line (V_d, ending at the release pose's hand), the line, and a quintic
# from the release to rest at the follow-through pose. The times set the two quintics' lengths
# (wind-up to release, release to follow-through); the throw skill lengthens them when the
# torques need it, never the line.
name: pitch
description: an underhand first pitch with the right arm
groups: [right_arm]
keyframes:
  - time_s: 1.5
    joints: {RSP: 2.1, RSR: -0.15, RSY: 0.0, REB: -0.6, RWY: 0.0, RWP: 0.0}
    stop: true
  - time_s: 1.9
    joints: {RSP: 0.0, RSR: -0.15, RSY: 0.0, REB: -0.9, RWY: 0.0, RWP: 0.0}
  - time_s: 2.3
    joints: {RSP: -2.1, RSR: -0.15, RSY: 0.0, REB: -1.25, RWY: 0.0, RWP: 0.0}
    stop: true
