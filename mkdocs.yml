site_name: phev-marl
site_description: Multi-agent DRL energy management of a multi-mode plug-in hybrid
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Model:
      - The powertrain model: model.md
      - Driving cycles: cycles.md
      - Env card: env.md
  - Training:
      - Configs: configs.md
      - Training: training.md
      - Baselines: baselines.md
      - Metrics: metrics.md
  - Results:
      - Results: results.md
      - Reproduction: reproduction.md
  - Use:
      - Deployment: deployment.md
      - Integrations: integrations.md
      - Architecture: architecture.md
  - API reference:
      - phev_marl.sim: reference/sim.md
      - phev_marl.envs: reference/envs.md
      - phev_marl.control: reference/control.md
      - phev_marl.train: reference/train.md
      - phev_marl.evaluation: reference/evaluation.md
      - phev_marl.analysis: reference/analysis.md
      - phev_marl.cycles: reference/cycles.md
exclude_docs: |
  tools/
  figures/**/*.md
  figures/**/*.csv
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: warn
hooks:
  - docs/tools/mkdocs_hooks.py
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_submodules: true
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
