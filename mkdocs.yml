# The documentation site: `pip install -c constraints.txt -e ".[docs]"`, then `mkdocs serve`
# (or `mkdocs build --strict`, what tests/test_docs.py runs). The pages are docs/*.md; the
# result folders under docs/ (paper_rti/, sweep/, ppo/, ...) are the committed outputs the
# pages show, written by the commands printed above each table and figure.
site_name: auv-safe-gym
site_description: >-
  A Gymnasium AUV among spherical obstacles under ocean currents, with the MHE-based
  approximate robust CBF safety layer as a filter and an MPC planner.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow

exclude_docs: |
  _griffe/

not_in_nav: |
  /**/table.md
  /**/summary.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The environment: environment.md
  - The safety layer: design.md
  - Guides:
      - The paper's comparison: paper.md
      - Comparing agents: compare.md
      - Training PPO behind the filter: training.md
      - The policy's own safety: safe-rl.md
      - Robustness sweeps: sweeps.md
      - Beyond the design current: envelope.md
      - Watching the filter: watching.md
      - Extending: extending.md
  - Speed: speed.md
  - API reference:
      - auv_gym: api/auv_gym.md
      - safety: api/safety.md
      - agents: api/agents.md
      - agents.ppo, agents.sweep, agents.video: api/agents_jobs.md
  - Changelog: changelog.md
  - Appendix:
      - History of the PPO studies: ppo/README.md

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            extensions:
              - docs/_griffe/rst_markup.py:RstMarkup
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            separate_signature: true
            show_signature_annotations: true
            merge_init_into_class: true
            docstring_section_style: list
