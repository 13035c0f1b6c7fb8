site_name: napari-paperstrain
site_description: Paper strain and Poisson's ratio in tensile tests from photographs of a printed dot grid
repo_name: napari-paperstrain
docs_dir: docs
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
exclude_docs: |
  /_ext/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/_ext/sphinx_roles.py:SphinxRoles
            docstring_style: numpy
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_submodules: false
            show_if_no_docstring: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            merge_init_into_class: true
            docstring_section_style: table

nav:
  - Home: index.md
  - Method and design choices: method.md
  - napari guide: napari.md
  - Command line: cli.md
  - Projects and batch runs: projects.md
  - Test programmes and reports: programme.md
  - Camera geometry: geometry.md
  - Reference plates and the testing machine: rig.md
  - Accuracy and speed: accuracy.md
  - Robustness: robustness.md
  - Development: development.md
  - Engine API:
      - Entry points: api/index.md
      - io (frames and files): api/io.md
      - detect (ROI, RES, dots): api/detect.md
      - grid (assignment, corrections): api/grid.md
      - track (tracking and trust): api/track.md
      - geometry (camera view): api/geometry.md
      - strain (strain and Poisson): api/strain.md
      - rig (plates and machine): api/rig.md
      - synth (synthetic data): api/synth.md
