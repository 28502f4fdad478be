# yaml-language-server: $schema=../docs/job.schema.json
# The wing fold, the paper's hardest case (its Figure 5): a wing skinned to a shoulder/elbow/wrist
# armature folds its outer half up and over the inner half between frames 1 and 48. Two coats:
# contour feathers over the whole wing (small at the leading edge, larger towards the trailing
# edge) and a row of flight feathers along the trailing edge. Keys are attached to the surface, so
# the feathers stay parallel to the wing as it moves; keys at frame 48 shrink the outer feathers and
# turn the tip's flight feathers in towards the wing as it closes.
#   farmcoat run jobs/wingfold.yaml -j 2        (writes out/wingfold/)
#
# Vertex numbers: the wing (scenes/wing/build.py) is 80 sections from root (x = 0) to tip (x = 3) of
# 36 vertices each, vertex = 36 * section + k; k = 0 is the leading edge (+z), k = 1..17 the upper
# surface, k = 18 the trailing edge, k = 19..35 the lower surface.
name: wingfold
frames: 1-41x10,48     # 1, 11, 21, 31, 41, 48
fps: 24
output: ../out/wingfold
seed: 5
body:
  mesh: ../scenes/wing/wing.glb
  animation: fold
coats:
  - name: contour
    template: builtin:contour
    field: {n1: 0.3, n2: 0.03, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    # Each feather on its own level set, planned in the key state of each of the job's frames,
    # those that would stand more than half a feather's length off the skin left out, then those
    # that still meet another, a flight feather or dip into the wing in the pose of one of the
    # job's frames (untangle; README: the deform modes): over frames 1-48, no intersecting pair,
    # none with the flight feathers, no vertex inside and no tip moving more than 0.1 feather
    # lengths in a frame, against field-line's 8726-10551 pairs a frame and 188 such pops. The
    # flight feathers reach past the wing's edge, which levels would squash onto it: they stay on
    # field.
    deform: levels
    max_stem: 0.5
    untangle: true
    keys:
      # Upper surface, mid chord: inner, middle and outer wing, pointing back (towards -z).
      - vertex: 369
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.16}]
      - vertex: 1449
        curve:
          - {frame: 1, direction: [0, 0, -1], length: 0.12}
          - {frame: 48, direction: [0, 0, -1], length: 0.1}
      - vertex: 2529
        curve:
          - {frame: 1, direction: [0.3, 0, -1], length: 0.08}
          - {frame: 48, direction: [0, 0, -1], length: 0.06}
      # Leading edge (upper side): small feathers.
      - vertex: 363
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.07}]
      - vertex: 1443
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.06}]
      # Upper surface near the trailing edge: the largest coverts, over the flight feathers' bases.
      - vertex: 375
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.2}]
      - vertex: 1455
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.15}]
      # Lower surface, mid chord.
      - vertex: 387
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.14}]
      - vertex: 1467
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.1}]
  - name: flight
    template: builtin:flight
    # Every other trailing-edge vertex, from section 2 to the tip.
    roots:
      indices: [90, 162, 234, 306, 378, 450, 522, 594, 666, 738, 810, 882, 954, 1026, 1098, 1170, 1242,
                1314, 1386, 1458, 1530, 1602, 1674, 1746, 1818, 1890, 1962, 2034, 2106, 2178, 2250, 2322,
                2394, 2466, 2538, 2610, 2682, 2754, 2826]
    # A strong push along the trailing edge's normal (n1 3) that holds well past the feathers' length
    # (n2 2), and a tangent term that fades faster than the normal one (k2 < k1), carry the feathers
    # straight back off the edge instead of wrapping them round under the wing. The smooth cut-off
    # keeps the field continuous where a feather's nearest vertices change as the wing folds: no
    # tip moves more than 0.1 feather lengths in a frame (7 do with FIELD.md's hard sums).
    field: {n1: 3, n2: 2, k1: 8, k2: 6, b: 0.01, neighbours: 10, cutoff: smooth}
    # Keys on the upper surface only, next to the trailing edge: carried round the edge, the
    # orientation there points down across it, so the vanes' width (T x N) runs along the span and
    # they lie flat. (Keys on the lower surface too would leave the edge's orientation undecided,
    # spanwise, and stand the vanes on edge.)
    keys:
      - vertex: 376
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.6}]
      - vertex: 1456
        curve:
          - {frame: 1, direction: [0.1, 0, -1], length: 0.7}
          - {frame: 48, direction: [-0.4, 0, -1], length: 0.6}
      - vertex: 2536
        curve:
          - {frame: 1, direction: [0.5, 0, -1], length: 0.9}
          - {frame: 48, direction: [-1, 0, -0.5], length: 0.7}
render:
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera:               # above and behind the wing, following it in as it folds
    origin: [{frame: 1, value: [1.9, 3.6, -4.0]}, {frame: 48, value: [1.1, 3.3, -3.6]}]
    target: [{frame: 1, value: [1.6, 0.1, -0.6]}, {frame: 48, value: [0.45, 0.4, -0.6]}]
    fov: 50
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [-0.3, -1, 0.5], irradiance: [2.2, 2.1, 1.9]}
  body_material: {type: diffuse, colour: [0.25, 0.2, 0.15]}
  coat_materials:
    contour: {type: principled, colour: [0.5, 0.4, 0.3], roughness: 0.5, variation: 0.15}
    flight: {type: principled, colour: [0.3, 0.22, 0.15], roughness: 0.5, variation: 0.15}
