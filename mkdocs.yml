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
  - docs/hooks/changelog.py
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
      - Fly real autopilots: autopilots.md
      - Shield and radio links: safety.md
      - Speed: speed.md
      - Extend fwflock: extend.md
  - Results: results.md
  - Research notebook:
      - research/index.md
      - Training:
          - The critic collapses: research/critic-collapse.md
          - Exploration units: research/exploration-units.md
          - Leader-mixture ablations: research/leader-mixture.md
          - Fine-tuning: research/fine-tuning.md
      - Shipped policies:
          - scaled, 3,000 episodes: research/scaled-3000.md
          - scaled, three seeds: research/scaled-three-seeds.md
          - SEMP: research/shipped-semp.md
          - Time to quality: research/time-to-quality.md
          - CNNMP: research/shipped-cnnmp.md
          - LSTM and SA: research/shipped-lstm-sa.md
          - In the kinematic model's wind: research/kinematic-wind.md
      - JSBSim:
          - The X8's autopilot and fit: research/jsbsim-autopilot.md
          - Every shipped policy: research/jsbsim-transfer.md
          - Randomized dynamics: research/dynamics-randomization.md
          - In strong wind: research/jsbsim-wind.md
      - Fly real autopilots:
          - The MAVLink loop: research/mavlink-loop.md
      - Shield and links:
          - On perfect links: research/shield-perfect-links.md
          - The 50-flock grid: research/links-grid.md
          - Shield settings: research/shield-variants.md
          - Training through links: research/links-training.md
          - The leader suite: research/links-suite.md
          - The station's commands: research/station-commands.md
          - What is left: research/safety-limits.md
      - Speed and the station:
          - Training speed: research/training-speed.md
          - The station under load: research/gcs-stalls.md
  - Reference:
      - CLI: cli.md
      - Settings (--set): settings.md
      - Python API: api.md
      - Layout: layout.md
      - Testing: testing.md
      - Glossary: glossary.md
      - Changelog: changelog.md
