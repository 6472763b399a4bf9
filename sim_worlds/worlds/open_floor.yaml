# An open floor: no valve, no ball, nothing near the robot (motion-capture playback, standing tests).
name: open_floor
seed: 0
valve: null
robot:
  start: {x: 0.0, y: 0.0, yaw_deg: 0.0}
