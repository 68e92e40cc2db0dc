site_name: twip
site_description: >-
  Model predictive control of two-wheeled inverted pendulum robots by Dynamic Model
  Decomposition (Shen & Hong)
docs_dir: docs
# The study's raw JSON lines stay in the repository, out of the built site.
exclude_docs: |
  *.py
  robustness-results/
  *.jsonl
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - griffe_sphinx  # `#:` comments above attributes are their docstrings
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the numba kernels carry no annotations
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions: conventions.md
  - Tutorials:
      - Station keeping: tutorials/station-keeping.md
      - Velocity tracking: tutorials/velocity-tracking.md
      - Path following: tutorials/path-following.md
      - Bring your own robot: tutorials/your-robot.md
      - Bring your own plant: tutorials/your-plant.md
      - Bring your own solver: tutorials/your-solver.md
  - Guides:
      - Robots, adapters and import: robots.md
      - Gymnasium environments: gymnasium.md
      - Real time and the live view: realtime.md
      - Fidelity to Section IV: fidelity.md
      - Robustness and the study on Dask: robustness.md
      - Robustness results: robustness-results.md
      - Performance: performance.md
  - Command line: cli.md
  - Reading a run: outputs.md
  - API reference:
      - Package, parameters, errors: api/twip.md
      - Model and plants: api/model.md
      - MuJoCo plant: api/mujoco.md
      - Robots, adapter, import: api/robots.md
      - DMD-MPC: api/mpc.md
      - PyBullet plant: api/pybullet.md
      - Controllers: api/controllers.md
      - Scenarios and runs: api/scenarios.md
      - Sensors, estimation, robustness: api/robustness.md
      - Real time and the live view: api/realtime.md
      - Gymnasium environments: api/envs.md
      - Figures: api/plots.md
      - Command line (module): api/cli.md
  - Changelog: changelog.md
