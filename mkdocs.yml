# The documentation site: `mkdocs build --strict` (scripts/test.sh runs it) or `mkdocs serve`.
site_name: farmcoat
site_description: Field-line feather coats, rendered headless on a render farm
docs_dir: docs
site_dir: build/site
strict: true
# The scripts that draw the images and the hooks stay out of the site.
exclude_docs: |
  *.py
hooks:
  - docs/hooks.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  font: false # the system's fonts: nothing is fetched from outside
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    primary: brown
    accent: deep orange
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Coat your own creature: tutorials/coat-a-creature.md
      - Animate a wing fold: tutorials/wing-fold.md
      - Into Nuke and Blender: tutorials/nuke-and-blender.md
      - A farm on two machines: tutorials/two-machine-farm.md
  - How-to guides:
      - Golden images in CI: how-to/goldens-in-ci.md
      - SLURM, OpenCue and Deadline: how-to/farm-managers.md
      - Level of detail: how-to/level-of-detail.md
      - Colour maps and regions: how-to/colour-maps.md
      - The disk cache: how-to/disk-cache.md
      - Memory budgets: how-to/memory.md
  - Reference:
      - The job file: reference/job-file.md
      - The command line: reference/cli.md
      - The library: reference/api.md
      - The run directory and manifest: reference/manifest.md
      - Environment variables: reference/environment.md
  - Explanation:
      - The method: explanation/method.md
      - The deform modes: explanation/deform-modes.md
      - What the farm guarantees: explanation/farm.md
  - Benchmarks: benchmarks.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            heading_level: 3
            members_order: source
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
  - mkdocs-click
