# The documentation site: `pip install -e '.[docs]'`, then `mkdocs serve` (live) or
# `mkdocs build --strict` (CI, .ci/run: any warning fails; NO_MKDOCS_2_WARNING=1 quiets
# mkdocs-material's notice). Pages are docs/*.md; the API reference is written from the docstrings by mkdocstrings; docs/generated/ holds the tables
# that a command of the project writes (each says which), included into the pages.
site_name: gmti-bias
site_description: Sensor bias estimation for airborne GMTI tracking, simulated and explored
docs_dir: docs
strict: true
# Every kind of broken link is a warning, so --strict fails on it (links to files, and anchors).
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

nav:
  - Home: index.md
  - User guide:
      - The dashboard: dashboard.md
      - The command line: cli.md
      - Scenario files: scenarios.md
      - Sweeps: sweeps.md
      - "Recorded data (STANAG 4607)": recorded_data.md
      - "Where to put a reflector (gmti-bias plan)": planning.md
  - The science:
      - What is modelled: model.md
      - "The estimators: decoupled, coupled, consider": estimators.md
      - Consistency and bounds: consistency.md
      - "Figure 4, and where this differs from the paper": figure4.md
      - More measured results: results.md
  - Performance: speed.md
  - API reference:
      - The facade (core.api): api/facade.md
      - Scenarios (core.scenario): api/scenario.md
      - Results (core.evaluation): api/evaluation.md
      - Estimation (core.estimation): api/estimation.md
      - Recorded data (core.io): api/io.md

# Generated tables are included into the pages (pymdownx.snippets), not pages of their own.
exclude_docs: |
  generated/

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
