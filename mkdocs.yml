site_name: jarc
site_description: Differentiable JAX simulation of electro-hydraulic systems under Adaptive Robust Control
strict: true
# the figure script makes docs/figures/; it is not a page
exclude_docs: |
  scripts/
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: "¤"
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            heading_level: 3
            filters: ["!^_"]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - concepts/engine.md
      - concepts/scenarios.md
      - concepts/triggers.md
      - concepts/estimators.md
  - How-to guides:
      - guides/differentiable-plant.md
      - guides/montecarlo.md
      - guides/several-machines.md
      - guides/tuning.md
      - guides/pareto.md
      - guides/summary-json.md
  - Models:
      - models/quarter_car.md
      - models/cylinder.md
  - Reproductions:
      - reproductions/quarter_car.md
      - reproductions/cylinder.md
  - Performance:
      - performance.md
      - benchmarks.md
  - API reference:
      - api/jarc.md
      - api/plants.md
      - api/signals.md
      - api/control.md
      - api/metrics.md
      - api/stability.md
      - api/stats.md
      - api/distributions.md
      - api/plots.md
      - api/runtime.md
      - api/io.md
      - api/extend.md
      - api/studies_quarter_car.md
      - api/studies_cylinder.md
      - api/tuning.md
      - api/tuning_estimators.md
      - api/tuning_search.md
      - api/tuning_experiments.md
      - api/tuning_plots.md
      - api/tuning_io.md
      - api/tuning_papers.md
      - api/tuning_papers_quarter_car.md
      - api/tuning_papers_cylinder.md
