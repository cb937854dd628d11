site_name: bloomtrack
site_description: Find and follow the front of an algal bloom with an AUV, using CMEMS satellite images as prior knowledge
repo_url: ""
docs_dir: docs
strict: true
theme:
  name: material
exclude_docs: |
  gen_reference.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 3
            docstring_style: sphinx
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Tutorials:
      - What a mission writes: outputs.md
      - The paper's mission: paper-mission.md
      - Plans and the behaviour tree: plans.md
      - Field trials and replay: field-trial.md
      - The operator console: console.md
      - Bags and bridges: bags-and-bridges.md
      - On a real vehicle: vehicles.md
      - Sweeps (the sensitivity study): sensitivity.md
      - Fleets and moving fronts: fleet-and-moving-front.md
      - The bloom map: bloom-map.md
  - Reference:
      - Commands: reference/cli.md
      - Config keys: reference/config.md
      - Mission log: reference/log.md
      - Python API: reference/api.md
      - Commands in short: commands.md
      - Bad input: bad-input.md
      - Data: data.md
  - Explanation:
      - Architecture: architecture.md
      - Layout: layout.md
      - The GP engine: gp-engine.md
      - Vehicle models: vehicle-models.md
      - Speed: speed.md
  - Results:
      - The field trial under both truths: results/field_trial.md
      - The bloom map's speed and accuracy: results/bloom_map.md
      - Closed contours on the paper's mission: results/closed_contours.md
