site_name: formation
site_description: Batched JAX simulator of air-bearing Slider platforms flying in formation
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
extra_css:
  - stylesheets/extra.css
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  # `--8<-- "scenarios/docking_v1.toml"` includes a repository file (docs/scenarios.md);
  # a missing file fails the build.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # Shapes and units are documented in prose; types live in annotations.
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
not_in_nav: |
  scripts/
nav:
  - Home: index.md
  - Model:
      - The Slider: model.md
      - Air: air.md
      - Open-loop study: openloop.md
      - Allocation: allocation.md
      - World: world.md
      - Gradients and fitting: fit.md
  - Using it:
      - Scenarios: scenarios.md
      - Policies: policies.md
      - PettingZoo env: env.md
      - Sweeps: sweeps.md
      - Visualization: visualization.md
      - Command line: cli.md
  - Engineering:
      - Architecture: architecture.md
      - Performance: performance.md
      - API reference: api.md
