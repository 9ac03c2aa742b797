site_name: wingbo
site_description: Design hovering flapping wings with a differentiable UBET model, surrogates and constrained Bayesian optimisation.
docs_dir: docs
strict: true

theme:
  name: material
  font: false            # system fonts: the site builds and reads without the internet
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
      accent: indigo

plugins:
  - search
  - offline              # the built site works from file:// (search included)
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              returns_multiple_items: false   # a Returns: block is one value, its lines one description
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

extra_css:
  - javascripts/katex/katex.min.css
  - stylesheets/extra.css
extra_javascript:
  - javascripts/katex/katex.min.js
  - javascripts/katex/auto-render.min.js
  - javascripts/katex.js

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Guides:
      - The model: model.md
      - Problems and design spaces: problems.md
      - Optimisers: optimizers.md
      - How bo works: bo.md
      - Multi-objective design: multi_objective.md
      - Several objectives (mobo): mobo.md
      - Runs and records: records_and_runner.md
      - The command line: cli.md
      - Scaling out (Ray, CUDA): scaling.md
      - Development: development.md
  - Experiments:
      - Reproduce the paper: reproduce.md
      - Compare optimisers: compare.md
      - Benchmark: benchmark.md
      - Multi-objective benchmark: mo_benchmark.md
      - Datasets: datasets.md
      - Surrogates: surrogates.md
      - Convergence notebook: notebook.md
      - Design studies: studies.md
  - Results: results.md
  - API reference:
      - Overview: reference/index.md
      - Design space: reference/space.md
      - Model: reference/physics.md
      - Problems: reference/problems.md
      - Optimisers: reference/optim.md
      - Runs: reference/runs.md
      - Records: reference/records.md
      - Surrogates: reference/surrogates.md
      - Jobs: reference/jobs.md
      - Parallel: reference/parallel.md
      - Errors: reference/errors.md
      - Command line: reference/cli.md
