# The demo: Spot the cow in a coat of contour feathers, the camera turning a little around her,
# the feathers on her back lifting and shrinking as the keys change. Renders in seconds.
#   farmcoat run jobs/demo.yaml        (writes out/demo/)
name: demo
frames: 1-4
fps: 24
output: ../out/demo
seed: 7
body:
  mesh: ../scenes/assets/spot.obj
coats:
  - name: contour
    template: builtin:contour
    field: {n1: 0.5, n2: 0.04, k1: 8, k2: 8, b: 0.01, neighbours: 10}
    keys:
      - near: [0.0, -0.08, 1.05]      # snout: small feathers pointing back over the head
        curve: [{frame: 1, direction: [0, 0.3, -1], length: 0.05}]
      - near: [0.0, 0.55, 0.0]        # back
        curve:
          - {frame: 1, direction: [0, 0, -1], length: 0.12}
          - {frame: 4, direction: [0.4, 0, -1], length: 0.09}
      - near: [0.0, 0.3, -0.67]       # rump
        curve: [{frame: 1, direction: [0, -1, -0.2], length: 0.1}]
      - near: [0.0, -0.45, 0.0]       # belly
        curve: [{frame: 1, direction: [0, 0, -1], length: 0.08}]
render:
  renderer: mitsuba
  width: 320
  height: 240
  spp: 16
  png: true
  camera:
    origin: [{frame: 1, value: [2.6, 0.9, 2.2]}, {frame: 4, value: [2.9, 1.0, 1.6]}]
    target: [0, 0.1, 0.1]
    fov: 38
  lights:
    - {type: constant, radiance: [0.35, 0.38, 0.45]}
    - {type: directional, direction: [-0.5, -1, -0.4], irradiance: [2.6, 2.5, 2.3]}
  body_material: {type: diffuse, colour: [0.8, 0.75, 0.7]}
  coat_materials:
    contour: {type: principled, colour: [0.55, 0.38, 0.22], roughness: 0.55, variation: 0.2}
