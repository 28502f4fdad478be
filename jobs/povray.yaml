# yaml-language-server: $schema=../docs/job.schema.json
# The demo's first frame rendered by POV-Ray 3.7 instead of Mitsuba 3: the same scene (coat, camera,
# lights, materials) translated to a .pov file, so the two renderers' images line up pixel for pixel
# (POV-Ray has no ambient occlusion from the constant light, so its shadows are lighter).
#   farmcoat run jobs/povray.yaml        (writes out/povray/; needs povray on PATH)
name: povray
frames: 1
fps: 24
output: ../out/povray
seed: 7
body:
  mesh: ../scenes/assets/spot.obj
coats:
  - name: contour
    template: builtin:contour
    field: {n1: 0.3, n2: 0.03, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    deform: levels    # as the demo's coat (jobs/demo.yaml)
    max_stem: 0.5
    untangle: true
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
render:
  renderer: povray
  width: 320
  height: 240
  spp: 16
  png: true
  camera:
    origin: [{frame: 1, value: [3.5, 1.2, -2.1]}, {frame: 4, value: [3.8, 1.3, -1.0]}]
    target: [0, 0.1, 0.15]
    fov: 40
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [-0.2, -1, 0.8], irradiance: [2.2, 2.1, 1.9]}
  body_material: {type: diffuse, colour: [0.3, 0.22, 0.15]}
  coat_materials:
    contour: {type: principled, colour: [0.5, 0.32, 0.18], roughness: 0.55, variation: 0.25}
