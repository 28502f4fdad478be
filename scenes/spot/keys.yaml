# Key vectors for Spot (scenes/assets/spot.obj), the demo's keys (farmcoat coat takes them at the first keyframe unless --frame says otherwise):
# feathers run from the head (-z) back to the tail (+z) and down the legs; small on the face, large
# on the back. Lengths are feather sizes in mesh units (Spot is 1.7 long, her vertices ~0.045 apart).
#   farmcoat coat scenes/assets/spot.obj --keys scenes/spot/keys.yaml --n1 0.3 --n2 0.03 --out coat.ply
keys:
  - near: [0.0, 0.30, -0.67]      # snout: small feathers pointing up the face
    curve: [{frame: 1, direction: [0, 1, 0], length: 0.06}]
  - near: [0.0, 0.76, -0.45]      # between the horns: back over the head
    curve: [{frame: 1, direction: [0, 0, 1], length: 0.08}]
  - near: [0.0, 0.30, 0.31]       # back
    curve:
      - {frame: 1, direction: [0, 0, 1], length: 0.15}
      - {frame: 4, direction: [0.4, 0, 1], length: 0.12}
  - near: [0.0, 0.19, 0.81]       # rump
    curve: [{frame: 1, direction: [0, -0.5, 1], length: 0.15}]
  - near: [0.0, -0.08, 1.05]      # tail
    curve: [{frame: 1, direction: [0, -1, 0], length: 0.1}]
  - near: [0.0, -0.53, 0.42]      # belly
    curve: [{frame: 1, direction: [0, 0, 1], length: 0.12}]
  - near: [0.0, -0.13, -0.21]     # chest
    curve: [{frame: 1, direction: [0, -1, 0.3], length: 0.1}]
  - near: [0.36, -0.05, 0.39]     # flanks
    curve: [{frame: 1, direction: [0, -0.3, 1], length: 0.15}]
  - near: [-0.36, -0.05, 0.39]
    curve: [{frame: 1, direction: [0, -0.3, 1], length: 0.15}]
  - near: [0.23, -0.7, 0.03]      # feet: down the legs
    curve: [{frame: 1, direction: [0, -1, 0], length: 0.09}]
  - near: [-0.23, -0.7, 0.03]
    curve: [{frame: 1, direction: [0, -1, 0], length: 0.09}]
  - near: [0.2, -0.7, 0.79]
    curve: [{frame: 1, direction: [0, -1, 0], length: 0.09}]
  - near: [-0.2, -0.7, 0.79]
    curve: [{frame: 1, direction: [0, -1, 0], length: 0.09}]
