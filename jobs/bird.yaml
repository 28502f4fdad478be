# yaml-language-server: $schema=../docs/job.schema.json
# A flapping bird (issue 12): the skinned body of scenes/bird/build.py (two wingbeats, then the
# wings fold in; the head turns) in six coats, as a bird has them:
#   contour      vaned contour feathers over the body, small on the head, largest on the back
#   down         fluffy down under the contour feathers (lower lift, so they stay beneath)
#   coverts      the wings' coverts, small at the leading edge, long over the flight feathers' bases
#   secondaries  remiges along the arm's trailing edge
#   primaries    remiges along the hand's trailing edge, fanning out, turning in as the wing folds
#   rectrices    the tail feathers, fanned
# About 25 000 feathers. Roots come from the masks the build script writes (scenes/bird/masks/).
#   farmcoat run jobs/bird.yaml -j 2        (writes out/bird/; --frames 1-48 for the whole flap)
#
# Axes: +y up, the head towards +z, the left wing along +x. At rest the wings are spread: the bone
# runs along each wing's leading edge (shoulder x 0.26, elbow 0.82, wrist 1.34, tip 1.9, at y about
# 0.18, z from 0.28 down to 0); the trailing edge lies about 0.3 behind it. Keys are in surface
# space, so they ride on the wings as they beat.
name: bird
frames: 1,8,12,24,36,48   # the top of the beat, the downstroke, its bottom, the top, the bottom, folded
fps: 24
output: ../out/bird
seed: 12
body:
  mesh: ../scenes/bird/bird.glb
  animation: flap
coats:
  - name: down
    template: builtin:down
    roots: {mask_file: ../scenes/bird/masks/body.npy}
    field: {n1: 0.1, n2: 0.02, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [0.0, 0.36, 0.0]
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.07}]
      - near: [0.0, -0.36, 0.0]
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.06}]
      - near: [0.0, 0.74, 0.92]
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.03}]
      - near: [0.0, 0.1, 0.7]
        curve: [{frame: 1, direction: [0, -1, -0.4], length: 0.05}]
  - name: contour
    template: builtin:vane_contour
    roots: {mask_file: ../scenes/bird/masks/body.npy}
    field: {n1: 0.3, n2: 0.025, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [0.0, 0.74, 0.92]       # crown: small, back over the head
        curve: [{frame: 1, direction: [0, 0.2, -1], length: 0.05}]
      - near: [0.0, 0.42, 1.06]       # face, above the beak
        curve: [{frame: 1, direction: [0, 0.6, -1], length: 0.04}]
      - near: [0.0, 0.36, 1.0]        # chin and throat
        curve: [{frame: 1, direction: [0, -1, -0.5], length: 0.05}]
      - near: [0.0, 0.56, 0.58]       # nape
        curve: [{frame: 1, direction: [0, -0.6, -1], length: 0.09}]
      - near: [0.0, 0.1, 0.72]        # breast
        curve: [{frame: 1, direction: [0, -1, -0.4], length: 0.12}]
      - near: [0.0, 0.36, 0.0]        # back: the largest
        curve:
          - {frame: 1, direction: [0, 0, -1], length: 0.19}
          - {frame: 48, direction: [0, 0, -1], length: 0.17}
      - near: [0.0, -0.36, 0.0]       # belly
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.14}]
      - near: [0.34, 0.0, 0.0]        # flanks
        curve: [{frame: 1, direction: [0, -0.2, -1], length: 0.15}]
      - near: [-0.34, 0.0, 0.0]
        curve: [{frame: 1, direction: [0, -0.2, -1], length: 0.15}]
      - near: [0.0, 0.1, -0.85]       # upper tail coverts
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.16}]
      - near: [0.0, -0.03, -0.85]     # under the tail
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.13}]
      - near: [0.45, 0.25, 0.2]       # shoulders, where the wings join
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.13}]
      - near: [-0.45, 0.25, 0.2]
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.13}]
  - name: coverts
    template: builtin:covert
    roots: {mask_file: ../scenes/bird/masks/wings.npy}
    field: {n1: 0.3, n2: 0.025, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      # Upper surface: leading edge, mid chord, trailing edge; arm and hand, both wings.
      - {near: [0.6, 0.24, 0.3], curve: [{frame: 1, direction: [0, 0, -1], length: 0.07}]}
      - {near: [-0.6, 0.24, 0.3], curve: [{frame: 1, direction: [0, 0, -1], length: 0.07}]}
      - {near: [0.6, 0.27, 0.12], curve: [{frame: 1, direction: [0, 0, -1], length: 0.13}]}
      - {near: [-0.6, 0.27, 0.12], curve: [{frame: 1, direction: [0, 0, -1], length: 0.13}]}
      - {near: [0.6, 0.22, -0.06], curve: [{frame: 1, direction: [0, 0, -1], length: 0.2}]}
      - {near: [-0.6, 0.22, -0.06], curve: [{frame: 1, direction: [0, 0, -1], length: 0.2}]}
      - {near: [1.5, 0.23, 0.06], curve: [{frame: 1, direction: [0.3, 0, -1], length: 0.1}]}
      - {near: [-1.5, 0.23, 0.06], curve: [{frame: 1, direction: [-0.3, 0, -1], length: 0.1}]}
      - {near: [1.8, 0.2, -0.05], curve: [{frame: 1, direction: [0.6, 0, -1], length: 0.07}]}
      - {near: [-1.8, 0.2, -0.05], curve: [{frame: 1, direction: [-0.6, 0, -1], length: 0.07}]}
      # Lower surface, mid chord.
      - {near: [0.7, 0.11, 0.1], curve: [{frame: 1, direction: [0, 0, -1], length: 0.13}]}
      - {near: [-0.7, 0.11, 0.1], curve: [{frame: 1, direction: [0, 0, -1], length: 0.13}]}
      - {near: [1.5, 0.14, 0.0], curve: [{frame: 1, direction: [0.3, 0, -1], length: 0.09}]}
      - {near: [-1.5, 0.14, 0.0], curve: [{frame: 1, direction: [-0.3, 0, -1], length: 0.09}]}
  - name: secondaries
    template: builtin:secondary
    roots: {mask_file: ../scenes/bird/masks/secondaries.npy}
    # As in jobs/wingfold.yaml: a strong push off the trailing edge that holds past the feathers'
    # length, and keys on the upper surface only, next to the edge, so the vanes lie flat.
    field: {n1: 3, n2: 2, k1: 8, k2: 6, b: 0.01, neighbours: 10}
    keys:
      - {near: [0.6, 0.22, -0.08], curve: [{frame: 1, direction: [0, 0, -1], length: 0.6}]}
      - {near: [-0.6, 0.22, -0.08], curve: [{frame: 1, direction: [0, 0, -1], length: 0.6}]}
      - near: [1.2, 0.22, -0.12]
        curve:
          - {frame: 1, direction: [0.1, 0, -1], length: 0.62}
          - {frame: 36, direction: [0.1, 0, -1], length: 0.62}
          - {frame: 48, direction: [-0.3, 0, -1], length: 0.55}
      - near: [-1.2, 0.22, -0.12]
        curve:
          - {frame: 1, direction: [-0.1, 0, -1], length: 0.62}
          - {frame: 36, direction: [-0.1, 0, -1], length: 0.62}
          - {frame: 48, direction: [0.3, 0, -1], length: 0.55}
  - name: primaries
    template: builtin:primary
    roots: {mask_file: ../scenes/bird/masks/primaries.npy}
    field: {n1: 3, n2: 2, k1: 8, k2: 6, b: 0.01, neighbours: 10}
    keys:
      # Fanned out on the beats (frames 1-36), turned in along the body as the wing folds.
      - near: [1.4, 0.22, -0.1]
        curve:
          - {frame: 1, direction: [0.3, 0, -1], length: 0.78}
          - {frame: 36, direction: [0.3, 0, -1], length: 0.78}
          - {frame: 48, direction: [-0.3, 0, -1], length: 0.7}
      - near: [-1.4, 0.22, -0.1]
        curve:
          - {frame: 1, direction: [-0.3, 0, -1], length: 0.78}
          - {frame: 36, direction: [-0.3, 0, -1], length: 0.78}
          - {frame: 48, direction: [0.3, 0, -1], length: 0.7}
      - near: [1.82, 0.2, -0.06]
        curve:
          - {frame: 1, direction: [1, 0, -0.6], length: 0.9}
          - {frame: 36, direction: [1, 0, -0.6], length: 0.9}
          - {frame: 48, direction: [0.2, 0, -1], length: 0.75}
      - near: [-1.82, 0.2, -0.06]
        curve:
          - {frame: 1, direction: [-1, 0, -0.6], length: 0.9}
          - {frame: 36, direction: [-1, 0, -0.6], length: 0.9}
          - {frame: 48, direction: [-0.2, 0, -1], length: 0.75}
  - name: rectrices
    template: builtin:rectrix
    roots: {mask_file: ../scenes/bird/masks/rectrices.npy}
    field: {n1: 3, n2: 2, k1: 8, k2: 6, b: 0.01, neighbours: 10}
    keys:
      - {near: [0.0, 0.1, -1.1], curve: [{frame: 1, direction: [0, 0, -1], length: 0.7}]}
      - {near: [0.22, 0.09, -1.05], curve: [{frame: 1, direction: [0.4, 0, -1], length: 0.62}]}
      - {near: [-0.22, 0.09, -1.05], curve: [{frame: 1, direction: [-0.4, 0, -1], length: 0.62}]}
render:
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera:               # in front, above and to the bird's left, turning a little round it
    origin: [{frame: 1, value: [3.4, 2.6, 3.2]}, {frame: 48, value: [2.6, 2.4, 3.9]}]
    target: [0.0, 0.15, -0.2]
    fov: 48
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [-0.3, -1, -0.5], irradiance: [2.4, 2.3, 2.1]}
  body_material: {type: diffuse, colour: [0.3, 0.25, 0.2]}
  # Patterns across each feather come from the templates' uv: tips, bars, a gradient from base to
  # tip; outline and barbs cut the vane's edge and its barb stripes through an opacity texture.
  coat_materials:
    down: {type: diffuse, colour: [0.62, 0.58, 0.54], variation: 0.1, outline: 0.6, barbs: 24, barb_gap: 0.85}
    contour:
      {type: principled, colour: [0.42, 0.28, 0.16], roughness: 0.55, variation: 0.2,
       tip_colour: [0.78, 0.66, 0.5], tip_length: 0.2, outline: 0.25, barbs: 40, barb_gap: 0.35}
    coverts:
      {type: principled, colour: [0.38, 0.26, 0.15], roughness: 0.5, variation: 0.15,
       bars: 2, bar_colour: [0.08, 0.06, 0.04], bar_width: 0.25,
       tip_colour: [0.82, 0.74, 0.6], tip_length: 0.15, outline: 0.2, barbs: 48, barb_gap: 0.3}
    secondaries:
      {type: principled, colour: [0.16, 0.12, 0.09], roughness: 0.45, variation: 0.1,
       tip_colour: [0.78, 0.72, 0.64], tip_length: 0.12, outline: 0.15, barbs: 80, barb_gap: 0.25}
    primaries:
      {type: principled, colour: [0.08, 0.07, 0.06], roughness: 0.45, variation: 0.1,
       tip_colour: [0.3, 0.27, 0.24], tip_length: 1.0, outline: 0.15, barbs: 90, barb_gap: 0.25}
    rectrices:
      {type: principled, colour: [0.24, 0.16, 0.09], roughness: 0.45, variation: 0.1,
       bars: 5, bar_colour: [0.06, 0.05, 0.04], bar_width: 0.3,
       tip_colour: [0.85, 0.8, 0.7], tip_length: 0.1, outline: 0.15, barbs: 80, barb_gap: 0.25}
