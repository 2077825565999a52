site_name: risk-aware-testbed
site_description: Simulation-in-the-loop testbed for risk-aware robot navigation
docs_dir: pages
site_dir: _site
strict: true
theme:
  name: material
  features: [navigation.sections, navigation.top, content.code.copy, search.highlight]
  palette:
    - scheme: default
      primary: indigo
markdown_extensions:
  - admonition
  - tables
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - gen-files:
      scripts: [gen_reference.py]
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [..]
          options:
            docstring_style: google
            # The project's docstrings group parameters ("start, goal: ...") and leave
            # types to the signatures.
            docstring_options: {warn_unknown_params: false, warn_missing_types: false}
            show_source: false
            members_order: source
            show_root_heading: false
            heading_level: 2
            filters: ["!^_"]
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - Your own site: tutorials/own-site.md
      - Your own localiser: tutorials/own-localiser.md
      - Real bags and logs: tutorials/real-data.md
      - Sweeps: tutorials/sweeps.md
      - A sweep on a Ray cluster: tutorials/ray-cluster.md
      - Gym environment and agents: tutorials/agents.md
  - Concepts:
      - Alignability: concepts/alignability.md
      - CorAl: concepts/coral.md
      - Map quality: concepts/map-quality.md
      - Planning: concepts/planning.md
      - Maps of dynamics: concepts/dynamics.md
      - People and forklifts: concepts/actors.md
      - The closed loop: concepts/closed-loop.md
      - Architecture: concepts/architecture.md
  - Reference:
      - Experiment spec: reference/spec.md
      - Command line: reference/cli.md
      - "API: worlds": reference/api/worlds.md
      - "API: quality": reference/api/quality.md
      - "API: planners": reference/api/planners.md
      - "API: testbed": reference/api/testbed.md
  - Results:
      - The main job: results/main-job.md
      - Mapping defects: results/mapping-defects.md
      - Speed: results/speed.md
  - Changelog: changelog.md
