# A tiny valid job used by tests/test_job.py: every section of the schema appears at least once.
name: tiny
frames: 1-10x3,12
fps: 24
output: ../out/tiny
seed: 3
body:
  mesh: octahedron.obj
coats:
  - name: contour
    template: builtin:contour
    roots: {every: 2}
    scale: [{frame: 1, value: 1.0}, {frame: 12, value: 2.0}]
    field: {n1: 0.5, n2: {interpolation: smooth, curve: [{frame: 1, value: 1.0}, {frame: 12, value: 0.5}]}, k1: 8, k2: 8, b: 0.01, neighbours: 4}
    keys:
      - vertex: 0
        interpolation: smooth
        curve:
          - {frame: 1, direction: [0, 1, 0], length: 0.12}
          - {frame: 12, direction: [0, 0, 1], length: 0.06}
      - near: [0, 0.9, 0.1]
        space: world
        interpolation: linear
        curve:
          - {frame: 1, direction: [1, 0, 0], length: 0.1}
  - name: down
    template: octahedron.obj
    roots: {region: {near: [0, 1, 0], radius: 1.5}}
    orientation: diffusion
    deform: rigid
    field: {n2: 2}
    keys:
      - vertex: 4
        curve: [{frame: 1, direction: [1, 0, 0], length: 0.2}]
render:
  renderer: mitsuba
  width: 64
  height: 48
  spp: 4
  aovs: [depth, feather_id]
  camera:
    origin: [{frame: 1, value: [0, 0, 5]}, {frame: 12, value: [5, 0, 0]}]
    target: [0, 0, 0]
    fov: 35
  lights:
    - {type: constant, radiance: [0.2, 0.2, 0.2]}
    - {type: directional, direction: [0, -1, -1], irradiance: [3, 3, 3]}
    - {type: area, position: [0, 4, 0], size: 2}
  body_material: {type: diffuse, colour: [0.7, 0.6, 0.5]}
  coat_materials:
    contour: {type: principled, colour: [0.4, 0.3, 0.2], roughness: 0.4, variation: 0.1}
check: {warn: 0.01, fail: 0.03}
