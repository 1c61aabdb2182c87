site_name: inverse-games
site_description: Bayesian inverse games in JAX
docs_dir: docs
# Broken links, anchors and pages left out of the nav fail `mkdocs build --strict`.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            # Docstrings name several parameters on one line ("a, b: ..."), which the
            # Google parser reports; they render as written.
            docstring_options:
              warnings: false
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 2
            members_order: source
            show_signature_annotations: false
            separate_signature: true
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
nav:
  - Home: index.md
  - Tutorials:
      - Define your own game: tutorials/own-game.md
      - Learn a belief: tutorials/learn-belief.md
      - Plan with it: tutorials/plan.md
      - The highway scenario: tutorials/highway.md
      - Camera frames: tutorials/camera.md
  - API reference:
      - solver: api/solver.md
      - games: api/games.md
      - scenarios: api/scenarios.md
      - simulation: api/simulation.md
      - data: api/data.md
      - inference: api/inference.md
      - planning: api/planning.md
      - evaluation: api/evaluation.md
      - perception: api/perception.md
      - rendering: api/rendering.md
      - viz: api/viz.md
  - Design rationale: design.md
  - Performance: performance.md
  - Reproduction report:
      - The report: reproduction.md
      - The belief study: belief.md
      - Multi-modal observations: multimodal.md
      - "Table: 1500 trials": study1500_table.md
      - "Table: the S1 study": s1_study_table.md
      - The first 1500-trial study: study1500_elbo.md
      - "Table: the first study": study1500_elbo_table.md
