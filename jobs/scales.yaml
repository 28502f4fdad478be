# yaml-language-server: $schema=../docs/job.schema.json
# A scale coat on a pine cone (the paper's Figure 10). The cone is 12 units tall and its vertices,
# one per scale, follow the golden-angle spiral of a real cone about 1 unit apart, so the paper's
# scale-coat cut-over n2 = 1 and k1 = k2 = 8 (its goldfish, Figure 7) mean here what they meant
# there. Its goldfish's n1 0.1 lays scales almost flat, as on a fish; a cone's thick, woody scales
# stand off it, so n1 is 0.8 (the paper gives no parameters for its cone; with n1 0.1 the thick
# scales lie too flat to clear each other and the coat looks patchy). Every scale points from the
# base up towards the apex and covers the root of the one above it; scales are small at the base
# and the apex, large round the middle.
#   farmcoat run jobs/scales.yaml        (writes out/scales/)
name: scales
frames: 1
output: ../out/scales
seed: 3
body:
  mesh: ../scenes/pinecone/pinecone.obj       # built by scenes/pinecone/build.py
coats:
  - name: scales
    template: builtin:scale
    field: {n1: 0.8, n2: 1, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [0, 0.5, 1.5]        # base
        curve: [{frame: 1, direction: [0, 1, 0], length: 1.1}]
      - near: [3.6, 4, 0]          # widest: the largest scales, all round
        curve: [{frame: 1, direction: [0, 1, 0], length: 2.0}]
      - near: [-3.6, 4, 0]
        curve: [{frame: 1, direction: [0, 1, 0], length: 2.0}]
      - near: [0, 4, 3.6]
        curve: [{frame: 1, direction: [0, 1, 0], length: 2.0}]
      - near: [0, 4, -3.6]
        curve: [{frame: 1, direction: [0, 1, 0], length: 2.0}]
      - near: [2, 9, 0]            # towards the apex
        curve: [{frame: 1, direction: [0, 1, 0], length: 1.4}]
      - near: [-2, 9, 0]
        curve: [{frame: 1, direction: [0, 1, 0], length: 1.4}]
render:
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera: {origin: [20, 12, 22.5], target: [0, 5.8, 0], fov: 40}
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [-1, -0.8, 0.2], irradiance: [2.4, 2.3, 2.1]}
  body_material: {type: diffuse, colour: [0.2, 0.13, 0.08]}
  coat_materials:
    scales: {type: principled, colour: [0.38, 0.22, 0.11], roughness: 0.6, variation: 0.2}
