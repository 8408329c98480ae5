site_name: Shared control with visualized assistive intent
site_description: A rig for shared-control studies with visualized assistive intent, over zenoh.
docs_dir: docs
strict: true
exclude_docs: |
  gen/
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen/pages.py
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The system: system.md
  - The services and their flags: services.md
  - Running a participant: participant.md
  - Simulated studies:
      - simulated-studies.md
      - Fitting the operator: fit.md
      - Power: power.md
  - Recordings and analysis: recordings.md
  - Deploying: deploying.md
  - Performance and what was measured: performance.md
  - Contributing:
      - contributing.md
      - Import layers: layers.md
  - Reference (generated):
      - Topics and messages: reference/topics.md
      - Flags: reference/flags.md
      - Settings: reference/settings.md
