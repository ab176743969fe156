site_name: profilometry
site_description: Laser profilometry of bulldozed granular dunes — calibration, heights, master curves, continuum models and DEM
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks/cli_reference.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            members_order: source
            show_source: false
            show_root_heading: true
            heading_level: 2
            filters: ["!^_"]
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Calibrate a rig: tutorials/calibrate.md
      - One experiment: tutorials/experiment.md
      - A campaign: tutorials/campaign.md
      - Models and DEM: tutorials/models.md
      - Surface velocity by PIV: tutorials/piv.md
      - Record an experiment: tutorials/acquire.md
  - User guide: guide.md
  - How-to: howto.md
  - Specification: spec.md
  - Validation: validation.md
  - DEM against the paper: dem.md
  - Reliability: reliability.md
  - Command line: cli.md
  - API reference:
      - Foundation: api/core.md
      - File formats: api/io.md
      - Algorithms: api/algorithms.md
      - Calibration: api/calibration.md
      - Models: api/models.md
