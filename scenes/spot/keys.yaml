# Key vectors for Spot (scenes/assets/spot.obj): feathers run from the snout (+z) to the tail (-z),
# smaller on the head. Lengths are feather sizes in mesh units (Spot is about 1.7 long).
keys:
  - near: [0.0, -0.08, 1.05]      # snout
    curve: [{frame: 1, direction: [0, 0.3, -1], length: 0.05}]
  - near: [0.0, 0.55, 0.0]        # top of the back
    curve: [{frame: 1, direction: [0, 0, -1], length: 0.11}]
  - near: [0.0, 0.3, -0.67]       # rump
    curve: [{frame: 1, direction: [0, -1, -0.2], length: 0.1}]
  - near: [0.0, -0.45, 0.0]       # belly
    curve: [{frame: 1, direction: [0, 0, -1], length: 0.08}]
