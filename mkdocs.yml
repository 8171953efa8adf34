site_name: hover_twin
site_description: A digital twin of the Quanser 3 DOF Hover in MuJoCo, with the paper's quaternion controller and Quanser's LQR
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              returns_multiple_items: false  # a Returns section is one description (with shapes), not a line per value
              warn_missing_types: false  # the types are the signature's; an unannotated argument's is in its description
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]

hooks:
  - docs/hooks.py

validation:
  nav:
    omitted_files: info
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

exclude_docs: |
  hooks.py

nav:
  - Home: index.md
  - The twin:
      - What the twin models: model.md
      - Conventions: conventions.md
  - Controllers:
      - Controllers: controllers.md
      - A learned controller: policy.md
  - Using the twin:
      - Command line: cli.md
      - Configuration: configuration.md
      - Rerun recordings: recordings.md
      - Python API: python-api.md
      - Sweeps: sweeps.md
      - Robustness study: robustness.md
      - Gymnasium: gymnasium.md
      - Real time: realtime.md
      - Input checks: input-checks.md
  - The twin against a real rig:
      - Your Quanser rig: rig-guide.md
      - Identification: identification.md
      - Choosing the keys by prediction: model-selection.md
      - A real rig's physics: rig-physics.md
      - The rig's gimbal: rig-gimbal.md
      - The twin against a real rig: real-rig.md
      - How far to trust the twin: trust.md
  - Development:
      - Speed: speed.md
      - Layout: layout.md
  - Reports:
      - Paper reproduction: report/paper_reproduction.md
      - Robustness study report: report/robustness.md
      - Rig report: report/rig.md
  - API reference: api.md
