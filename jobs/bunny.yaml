# yaml-language-server: $schema=../docs/job.schema.json
# The Stanford bunny (scenes/assets/stanford-bunny.obj, open at the bottom) in a coat of fur clumps,
# seen from the front and side, the camera moving a little round to her face between the frames.
#   farmcoat run jobs/bunny.yaml -j 2        (writes out/bunny/)
#
# The bunny is about 0.15 units across, faces -x with her ears up, +y, and has 35k
# vertices about 0.0015 apart, so the cut-over n2 is 0.002. A clump at every vertex would be 35k
# of them: the roots are thinned to one every 0.0027 units (about 5100 clumps), and the clumps are
# long enough (0.009 on the face and ears, 0.012 to 0.017 on the body, three to six root spacings)
# to cover the skin between them. The fur runs from the nose back over the head and down under the
# chin, out to the tips of the ears, back along the body and down the sides, the chest and the
# rump to the paws. n1 0.3 lays the clumps close to the body; the skin is a darker brown, so the
# little of it that shows between clumps reads as undercoat.
name: bunny
frames: 1-2
fps: 24
output: ../out/bunny
seed: 17
body:
  mesh: ../scenes/assets/stanford-bunny.obj
coats:
  - name: fur
    template: builtin:clump
    roots: {spacing: 0.0027}
    field: {n1: 0.3, n2: 0.002, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [-0.0947, 0.1242, 0.0203]   # nose: back up the face
        curve: [{frame: 1, direction: [1, 0.5, 0], length: 0.009}]
      - near: [-0.07, 0.15, 0.02]         # forehead: back between the ears
        curve: [{frame: 1, direction: [1, 0, -0.3], length: 0.012}]
      - near: [-0.0175, 0.1873, -0.0198]  # ears: out to the tips, short
        curve: [{frame: 1, direction: [1, 1, -1], length: 0.009}]
      - near: [-0.0653, 0.1796, -0.0603]
        curve: [{frame: 1, direction: [0, 0.4, -1], length: 0.009}]
      - near: [-0.0897, 0.0984, 0.0154]   # chin: down to the chest
        curve: [{frame: 1, direction: [0.5, -1, 0], length: 0.01}]
      - near: [-0.08, 0.1, 0.05]          # cheek: back and down
        curve: [{frame: 1, direction: [1, -0.6, 0], length: 0.012}]
      - near: [0.004, 0.132, 0.0125]      # back
        curve: [{frame: 1, direction: [1, -0.3, 0], length: 0.017}]
      - near: [0.061, 0.0623, 0.0111]     # rump: down to the tail
        curve: [{frame: 1, direction: [0.2, -1, 0], length: 0.015}]
      - near: [0.0, 0.08, 0.06]           # sides: down
        curve: [{frame: 1, direction: [0.6, -1, 0], length: 0.016}]
      - near: [0.0, 0.08, -0.04]
        curve: [{frame: 1, direction: [0.6, -1, 0], length: 0.016}]
      - near: [-0.085, 0.075, 0.03]       # chest: down to the front paws
        curve: [{frame: 1, direction: [0, -1, 0], length: 0.012}]
      - near: [-0.07, 0.035, 0.03]        # front paws
        curve: [{frame: 1, direction: [-1, -0.3, 0], length: 0.009}]
render:
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera:
    origin: [{frame: 1, value: [-0.24, 0.2, 0.33]}, {frame: 2, value: [-0.31, 0.21, 0.25]}]
    target: [0.0, 0.1, 0.0]
    fov: 36
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [0.5, -1, -0.6], irradiance: [2.2, 2.1, 1.9]}
  body_material: {type: diffuse, colour: [0.28, 0.2, 0.13]}
  coat_materials:
    fur: {type: principled, colour: [0.55, 0.4, 0.26], roughness: 0.7, variation: 0.2}
