site_name: nerfreach
site_description: Safe navigation among objects learned by neural radiance fields, via reachable sets.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.details
nav:
  - Home: index.md
  - What is guaranteed: guarantees.md
  - Moving obstacles: agents.md
  - The two MPC modes: modes.md
  - The radiance field: nerf.md
  - Campaigns: campaigns.md
  - Files and formats: formats.md
  - Benchmarks: benchmarks.md
  - The 7-DOF arm: arm.md
  - Notes:
      - notes/index.md
      - Measurements from the README: notes/readme-measurements.md
      - Radiance field tuning: notes/nerf-tuning.md
      - MPC solver tuning: notes/planning-tuning.md
      - Real captures: notes/real-captures.md
      - Tube ablation under adversarial errors: notes/adversarial-ablation.md
      - Arm measurements: notes/arm-measurements.md
