site_name: fwflock
site_description: Deep-RL flocking and collision avoidance for a dynamic squad of fixed-wing UAVs (PS-CACER + SEMP)
docs_dir: docs
site_dir: site
exclude_docs: |
  hooks/
strict: true
validation:
  links:
    anchors: warn
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 3
hooks:
  - docs/hooks/cli_reference.py
  - docs/hooks/settings_reference.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - The model: model.md
      - Networks: networks.md
      - Training: training.md
      - Evaluation: evaluation.md
      - Transfer to JSBSim: jsbsim.md
      - Ground control station: gcs.md
      - Shield and radio links: safety.md
      - Speed: speed.md
  - Results: results.md
  - Research notes: research.md
  - Reference:
      - CLI: cli.md
      - Settings (--set): settings.md
      - Python API: api.md
      - Layout: layout.md
      - Testing: testing.md
