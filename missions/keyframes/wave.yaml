# The right arm waves: up to the side with the forearm raised, two waves of the forearm, and back
# down to the home posture. Angles in rad; the format is described in motion/keyframes.py.
# Each piece is timed to stay within the arm's limits in the supervisor (8 rad/s^2, 80 rad/s^3):
# a rest-to-rest quintic over d rad in h s peaks at 5.77 d / h^2 and 60 d / h^3.
name: wave
description: the right arm waves hello
groups: [right_arm]
keyframes:
  # Raise: the upper arm out to the side (shoulder roll), turned so the elbow bends upwards (yaw).
  - time_s: 1.5
    joints: {RSP: 0.0, RSR: -1.4, RSY: -1.57, REB: -1.5, RWY: 0.0, RWP: 0.0}
    stop: true
  # Wave: the forearm swings out and in across the shoulder, twice.
  - time_s: 2.2
    joints: {REB: -1.2}
  - time_s: 3.0
    joints: {REB: -1.8}
  - time_s: 3.8
    joints: {REB: -1.2}
  - time_s: 4.6
    joints: {REB: -1.8}
  - time_s: 5.3
    joints: {REB: -1.5}
  # Down to the home posture's right arm.
  - time_s: 7.0
    joints: {RSP: 0.0, RSR: 0.0, RSY: 0.0, REB: -0.35, RWY: 0.0, RWP: 0.0}
