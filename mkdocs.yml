# The documentation site: `python -m mkdocs build --strict` (CI) or `python -m mkdocs serve`.
# Install its packages with `pip install -e ".[docs]"` (the `dev` extra has them too).
site_name: muscoord
site_description: Variable-impedance muscle coordination in legged locomotion (MuJoCo, TorchRL, SAC, Hydra)
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - The experiment: experiment.md
  - Training: training.md
  - Experiments: experiments.md
  - Fidelity, the headline row: fidelity.md
  - Fidelity, second run: fidelity2.md
  - Gymnasium and stable-baselines3: gym-sb3.md
  - Configuration: configuration.md
  - Python API: api.md
  - Architecture: architecture.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md

# Strict builds fail on every one of these: a broken link or anchor, a page not in nav.
validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
  # docs/changelog.md includes the top-level CHANGELOG.md (paths from the repository root)
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # the muscoord package from the repository root, read by griffe's static analysis:
          # nothing is imported (no torch, mujoco or torchrl needed to build the site)
          paths: [.]
          options:
            allow_inspection: false
            show_source: false
            heading_level: 3
            members_order: source
            show_root_heading: true
            show_root_full_path: true
            # muscoord's docstrings are prose with some "Args:" blocks; griffe's warnings on
            # them (a parameter without annotation, "width, height" named together) would
            # fail the strict build, so the Google parser reads them without warnings.
            docstring_style: google
            docstring_options:
              warnings: false
