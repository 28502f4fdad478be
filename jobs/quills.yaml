# yaml-language-server: $schema=../docs/job.schema.json
# The porcupine (the paper's Figure 9): a quill coat grown with the paper's own field parameters,
# n1 4, n2 15, k1 = k2 = 9, b 0.01, on a body at the scale those numbers were meant for (about 57
# units long; n2 is a distance in mesh units). The strong repulsion (n1 4) raises the quills well
# off the body; the cut-over at 15 units, beyond their length, keeps them rising as they sweep
# back from the head. Quills grow over the back and upper flanks; a short fur coat covers the
# rest (face, belly and legs).
#   farmcoat run jobs/quills.yaml        (writes out/quills/)
name: quills
frames: 1
output: ../out/quills
seed: 9
body:
  mesh: ../scenes/porcupine/porcupine.obj       # built by scenes/porcupine/build.py
coats:
  - name: quills
    template: builtin:quill
    roots: {region: {near: [-8, 30, 0], radius: 35}}
    field: {n1: 4, n2: 15, k1: 9, k2: 9, b: 0.01, neighbours: 10}
    keys:
      - near: [14, 10, 0]        # behind the head: short quills
        curve: [{frame: 1, direction: [-1, 0, 0], length: 5}]
      - near: [-5, 15, 0]        # the hump: the longest
        curve: [{frame: 1, direction: [-1, 0, 0], length: 10}]
      - near: [-24, 6, 0]        # rump
        curve: [{frame: 1, direction: [-1, -0.6, 0], length: 9}]
      - near: [0, 4, 14]         # flanks
        curve: [{frame: 1, direction: [-1, -0.3, 0], length: 7}]
      - near: [0, 4, -14]
        curve: [{frame: 1, direction: [-1, -0.3, 0], length: 7}]
  - name: fur
    template: builtin:clump
    field: {n1: 0.3, n2: 1, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [28, -4, 0]        # snout
        curve: [{frame: 1, direction: [-1, 0, 0], length: 1.5}]
      - near: [-5, 15, 0]
        curve: [{frame: 1, direction: [-1, 0, 0], length: 3}]
      - near: [0, -12, 0]        # belly
        curve: [{frame: 1, direction: [-1, 0, 0], length: 2.5}]
      - near: [0, 4, 14]
        curve: [{frame: 1, direction: [-1, -1, 0], length: 3}]
      - near: [0, 4, -14]
        curve: [{frame: 1, direction: [-1, -1, 0], length: 3}]
render:
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera: {origin: [64, 36, 90], target: [-3, 5, 0], fov: 40}
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [-0.3, -1, -0.5], irradiance: [2.4, 2.3, 2.1]}
  body_material: {type: diffuse, colour: [0.2, 0.15, 0.12]}
  coat_materials:
    quills: {type: principled, colour: [0.75, 0.7, 0.6], roughness: 0.4, variation: 0.25}
    fur: {type: diffuse, colour: [0.25, 0.18, 0.13], variation: 0.15}
