# yaml-language-server: $schema=../docs/job.schema.json
# Spot the cow in her own colours: a black-and-white patch texture on her UVs
# (scenes/spot/spot_patches.png, drawn by scenes/spot/build.py) textures her body and gives each
# contour feather the colour under its root; colour regions then make the feathers of her muzzle
# pink and of her hooves dark. The coat and keys are the demo's (jobs/demo.yaml), seen from her
# left side.
#   farmcoat run jobs/spot.yaml        (writes out/spot/)
name: spot
frames: 1
fps: 24
output: ../out/spot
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
        curve: [{frame: 1, direction: [0, 0, 1], length: 0.15}]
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
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera:
    origin: [3.3, 0.8, -1.9]
    target: [0, 0.1, 0.15]
    fov: 40
  lights:
    - {type: constant, radiance: [0.3, 0.33, 0.4]}
    - {type: directional, direction: [-0.2, -1, 0.8], irradiance: [2.2, 2.1, 1.9]}
  body_material: {type: diffuse, colour_map: ../scenes/spot/spot_patches.png}
  coat_materials:
    contour:
      type: principled
      roughness: 0.55
      variation: 0.15
      colour_map: ../scenes/spot/spot_patches.png   # each feather: the texture at its root's uv
      colour_regions:                                # then, over it, by where the root is
        - {region: {near: [0.0, 0.26, -0.66], radius: 0.1}, colour: [0.78, 0.45, 0.45]}    # muzzle
        - {region: {near: [0.23, -0.74, 0.03], radius: 0.11}, colour: [0.12, 0.1, 0.09]}   # hooves
        - {region: {near: [-0.23, -0.74, 0.03], radius: 0.11}, colour: [0.12, 0.1, 0.09]}
        - {region: {near: [0.2, -0.74, 0.79], radius: 0.11}, colour: [0.12, 0.1, 0.09]}
        - {region: {near: [-0.2, -0.74, 0.79], radius: 0.11}, colour: [0.12, 0.1, 0.09]}
