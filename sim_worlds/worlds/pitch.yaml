# The first pitch's world: an open floor, no valve, a baseball (73 mm, 0.145 kg) held in the right
# hand's fingers at the start. Every key is documented in the README.
name: pitch
seed: 0
valve: null
robot:
  start: {x: 0.0, y: 0.0, yaw_deg: 0.0}
ball:
  radius_m: 0.0365
  mass_kg: 0.145
  friction: 1.0
