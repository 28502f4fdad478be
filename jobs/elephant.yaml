# yaml-language-server: $schema=../docs/job.schema.json
# The elephant walk: libigl's skinned cartoon elephant (scenes/elephant/elephant.glb, 457 frames
# of a real walk cycle no one here animated) in a coat of fur clumps, five frames of its first five
# seconds. The fur falls from the top of the head down the body, arms, legs, ears and trunk; keys
# are attached to the surface, so the fur moves with the skin as the elephant walks.
#   farmcoat run jobs/elephant.yaml -j 2        (writes out/elephant/)
#
# The elephant is about 125 units tall with vertices about 2.5 apart, so the cut-over n2 is 2 and
# the clumps 4 to 8 units long (short on the trunk and ears, long on the body).
name: elephant
frames: 0-120x30        # 0, 30, 60, 90, 120
fps: 24
output: ../out/elephant
seed: 11
body: {mesh: ../scenes/elephant/elephant.glb, animation: walk}
coats:
  - name: fur
    template: builtin:clump
    field: {n1: 0.5, n2: 2.0, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    # Each clump on its own level set (README: the deform modes), the few that would stand more
    # than half a clump's length off the skin left out: 8 intersecting pairs at frame 0 against
    # field-line's 6905, 0.05 % of vertices inside the body against 2.95 %, less bald skin.
    deform: levels
    max_stem: 0.5
    keys:
      - near: [0, 124, -1]          # top of the head
        curve: [{frame: 0, direction: [0, 0, -1], length: 7}]
      - near: [-8.6, 101.7, 26.5]   # face
        curve: [{frame: 0, direction: [0, -1, 0], length: 6}]
      - near: [0, 85, 48]           # trunk tip
        curve: [{frame: 0, direction: [0, -1, 0.5], length: 4}]
      - near: [0, 80.7, 21.8]       # chest
        curve: [{frame: 0, direction: [0, -1, 0], length: 8}]
      - near: [0, 52.7, 32.4]       # belly
        curve: [{frame: 0, direction: [0, -1, 0], length: 8}]
      - near: [0, 58.6, -15.6]      # back
        curve: [{frame: 0, direction: [0, -1, 0], length: 8}]
      - near: [-44, 57.6, -0.9]     # hands: out along the arms
        curve: [{frame: 0, direction: [-1, -0.3, 0], length: 6}]
      - near: [44.5, 57.2, -0.7]
        curve: [{frame: 0, direction: [1, -0.3, 0], length: 6}]
      - near: [-54.5, 99.2, -18]    # ears: out to the rims
        curve: [{frame: 0, direction: [-1, -1, 0], length: 5}]
      - near: [53.4, 99.4, -17.8]
        curve: [{frame: 0, direction: [1, -1, 0], length: 5}]
      - near: [-15.5, 0, 10.5]      # feet
        curve: [{frame: 0, direction: [0, -1, 0], length: 6}]
      - near: [15.3, 0, 10.6]
        curve: [{frame: 0, direction: [0, -1, 0], length: 6}]
render:
  width: 320
  height: 240
  spp: 16
  png: true
  camera: {origin: [165, 110, 228], target: [5, 60, 0], fov: 42}
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [-0.5, -1, -0.6], irradiance: [2.2, 2.1, 1.9]}
  body_material: {type: diffuse, colour: [0.22, 0.15, 0.1]}
  coat_materials:
    fur: {type: principled, colour: [0.45, 0.28, 0.16], roughness: 0.7, variation: 0.2}
