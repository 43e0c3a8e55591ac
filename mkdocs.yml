# The documentation site: `bash scripts/docs.sh` builds it into site/ with warnings as errors.
site_name: reedrl
site_description: Preference-based RL on the current stack (PEBBLE, PrefPPO, REED, SURF, RUNE, MRN), tested and resumable.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  /_hooks/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

hooks:
  - docs/_hooks/figures.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            extensions:
              - docs/_hooks/griffe_docstrings.py:ReedrlDocstrings
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Getting started:
      - Install and test: install.md
      - Training from the command line: training.md
      - Profiles and presets: presets.md
      - Python API: python-api.md
      - Your own environment: own-environment.md
  - Methods:
      - Overview and flags: methods/index.md
      - PEBBLE and SAC: methods/pebble.md
      - Synthetic teachers: methods/teachers.md
      - Query samplers: methods/samplers.md
      - REED: methods/reed.md
      - SAF network ablation: methods/saf.md
      - Image observations: methods/pixels.md
      - Image-augmentation ablation: methods/image-aug.md
      - RUNE: methods/rune.md
      - SURF: methods/surf.md
      - MRN: methods/mrn.md
      - PrefPPO and PPO: methods/prefppo.md
      - Add a method: add-a-method.md
  - Using runs:
      - Human labelling: human-labelling.md
      - The run directory: run-directory.md
      - Reward stability and reuse: reward-stability.md
      - Sweeps: sweeps.md
      - Reports: reports.md
  - Results:
      - Overview: results/index.md
      - cpu-mini: results/cpu-mini.md
      - cpu-mini-spr: results/cpu-mini-spr.md
      - SURF, MRN and the combination: results/baselines.md
      - PrefPPO: results/prefppo.md
      - Fidelity against the authors' code: results/fidelity.md
  - Speed: speed.md
  - Deviations from the paper: deviations.md
  - Design: design.md
  - API reference:
      - reedrl (train, Run, load_reward): reference/api.md
      - reedrl.wrappers: reference/wrappers.md
      - reedrl.envs: reference/envs.md
      - Configuration: reference/config.md
      - Method registry: reference/registry.md
      - Loops and their parts: reference/loops.md
