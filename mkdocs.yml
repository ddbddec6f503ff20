site_name: Semi-active ankle RL testbed
site_description: Reinforcement-learning testbed for the damping controller of a semi-active prosthetic foot
docs_dir: docs
site_dir: build/site
strict: true
hooks:
  - docs/hooks/front_page.py
exclude_docs: |
  hooks/
  experiments/
theme:
  name: material
  features: [navigation.sections, navigation.top, search.highlight, content.code.copy]
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started:
      - Set-up and installation: setup.md
      - Simulate and calibrate: simulate.md
      - The model in brief: model.md
      - Configuration: configuration.md
  - Gait data:
      - Gait datasets: gait-datasets.md
      - Your own gait data: gait-import.md
      - Gait from a lab's own files: lab-files.md
      - Walks (ramps, stairs, standing): walks.md
  - Sensing:
      - Plantar-force sensing: sensing.md
      - Across sessions: sensing-cross-session.md
      - Gait events under continuous gait: gait-events.md
  - Control and learning:
      - Damper characterisation: damper.md
      - Gymnasium environments: environments.md
      - Controllers and compare: compare.md
      - The mode-aware baseline: mode-aware.md
      - Training: training.md
      - The headline result: headline.md
      - The headline's history: headline_summary.md
      - "Do no harm: earned authority": no-harm.md
      - Sweeps: sweeps.md
  - Hardware:
      - Deploy: deploy.md
      - Deploy latency: hardware-latency.md
      - Firmware in the loop: hardware-in-the-loop.md
      - Serial protocol: protocol.md
  - Reference:
      - Benchmarks: benchmarks.md
      - Reading the plots: plots.md
      - Architecture: architecture.md
      - Reliability: reliability.md
      - Data and licences: data-licences.md
