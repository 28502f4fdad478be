# yaml-language-server: $schema=../docs/job.schema.json
# A cow in a coat of contour feathers: the Viewpoint cow (scenes/assets/cow.obj, watertight, 2903
# vertices), seen from the front and side as the camera swings a little round her head.
#   farmcoat run jobs/cow.yaml -j 2        (writes out/cow/)
#
# The cow stands along x with her head towards +x, her tail towards -x and +y up (10.4 units
# long). Her vertices are unevenly spaced: about 0.12 apart on the head, 0.17 on the legs and 0.34
# on the body (mean edge 0.21), so the cut-over n2 is 0.2 and the feathers about three times the
# local spacing: 0.3 on the muzzle, 0.35 to 0.6 on the head and neck, 1.0 on the back and flanks,
# 0.38 down the legs. The keys lay the feathers from the muzzle back over the head, along the body
# to the tail and down the legs; on the thin horns, ears and tail the feathers are small (0.12 to
# 0.25), so none stands off a tip. n1 0.3 lifts each feather just enough to clear the ones it
# covers. (The mesh has one pinched vertex on the rump, so the orientation field falls back to the
# point-cloud solver and says so.)
name: cow
frames: 1-2
fps: 24
output: ../out/cow
seed: 13
body:
  mesh: ../scenes/assets/cow.obj
coats:
  - name: contour
    template: builtin:contour
    field: {n1: 0.3, n2: 0.2, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [6.0, 1.23, 0.1]        # muzzle: small feathers pointing up the face
        curve: [{frame: 1, direction: [-1, 0.4, 0], length: 0.3}]
      - near: [4.6, 2.5, 0.0]         # forehead: back over the head
        curve: [{frame: 1, direction: [-1, 0, 0], length: 0.35}]
      - near: [5.1, 2.76, 0.77]       # horns: back along them, tiny
        curve: [{frame: 1, direction: [-1, -0.2, 0], length: 0.12}]
      - near: [5.1, 2.76, -0.77]
        curve: [{frame: 1, direction: [-1, -0.2, 0], length: 0.12}]
      - near: [4.05, 2.34, 1.45]      # ears: out to the tips
        curve: [{frame: 1, direction: [0, 0, 1], length: 0.2}]
      - near: [4.05, 2.34, -1.45]
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.2}]
      - near: [3.34, -0.38, 0.0]      # chin: down the throat
        curve: [{frame: 1, direction: [-0.5, -1, 0], length: 0.35}]
      - near: [3.0, 2.1, 0.0]         # top of the neck
        curve: [{frame: 1, direction: [-1, 0, 0], length: 0.6}]
      - near: [0.5, 1.73, 0.0]        # back
        curve: [{frame: 1, direction: [-1, 0, 0], length: 1.0}]
      - near: [-3.2, 2.0, 0.0]        # rump
        curve: [{frame: 1, direction: [-1, -0.5, 0], length: 0.8}]
      - near: [-4.3, -1.0, 0.0]       # tail: down to its tip, small
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.25}]
      - near: [-4.2, -1.9, 0.0]
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.2}]
      - near: [-0.5, 0.0, 1.7]        # flanks
        curve: [{frame: 1, direction: [-1, -0.3, 0], length: 1.0}]
      - near: [-0.5, 0.0, -1.7]
        curve: [{frame: 1, direction: [-1, -0.3, 0], length: 1.0}]
      - near: [2.3, 0.0, 1.3]         # shoulders: turning down into the front legs
        curve: [{frame: 1, direction: [-1, -1, 0], length: 0.7}]
      - near: [2.3, 0.0, -1.3]
        curve: [{frame: 1, direction: [-1, -1, 0], length: 0.7}]
      - near: [-3.0, 0.0, 1.35]       # thighs: down into the hind legs
        curve: [{frame: 1, direction: [-0.3, -1, 0], length: 0.8}]
      - near: [-3.0, 0.0, -1.35]
        curve: [{frame: 1, direction: [-0.3, -1, 0], length: 0.8}]
      - near: [2.8, -1.0, 0.0]        # chest
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.6}]
      - near: [0.0, -1.7, 0.0]        # belly
        curve: [{frame: 1, direction: [-1, 0, 0], length: 0.8}]
      - near: [2.04, -3.5, 0.93]      # feet: down the legs
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.38}]
      - near: [2.04, -3.5, -0.93]
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.38}]
      - near: [-2.98, -3.5, 1.07]
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.38}]
      - near: [-2.98, -3.5, -1.07]
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.38}]
render:
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera:
    origin: [{frame: 1, value: [10, 3, 12.5]}, {frame: 2, value: [12.5, 3.3, 9.8]}]
    target: [0.8, -0.4, 0]
    fov: 40
  lights:
    - {type: constant, radiance: [0.2, 0.22, 0.27]}
    - {type: directional, direction: [-0.7, -1, -0.2], irradiance: [2.8, 2.65, 2.4]}
  body_material: {type: diffuse, colour: [0.22, 0.14, 0.09]}
  coat_materials:
    contour: {type: principled, colour: [0.42, 0.24, 0.12], roughness: 0.55, variation: 0.25}
