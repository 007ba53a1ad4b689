# The documentation site: `mkdocs build --strict` (tests/test_docs_site.py runs it), `mkdocs serve` to read it.
# Install the tools with `pip install -e ".[docs]"`.
site_name: cmarl
site_description: Contextual multi-agent RL environments (physics, skirmish, traffic) and CAID
repo_name: cmarl
docs_dir: docs
strict: true
validation:
  anchors: warn  # a link to a missing heading fails --strict too

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            # NamedTuple fields documented as :param: (buffer.py), and ``:raises TypeError, ValueError:``
            # (valid Sphinx, which griffe's parser reads as one malformed directive): the source's
            # style, not broken pages, so griffe's docstring-parsing warnings stay out of --strict
            docstring_options:
              warn_unknown_params: false
              warnings: false
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Environments:
      - Physics: physics.md
      - Skirmish: skirmish.md
      - Traffic: traffic.md
  - Contexts: contexts.md
  - Using the envs in other frameworks:
      - PettingZoo and Gymnasium: consumers/pettingzoo_gymnasium.md
      - TorchRL and BenchMARL: consumers/torchrl.md
      - BenchMARL task family: consumers/benchmarl.md
      - SB3 with SuperSuit: consumers/sb3_supersuit.md
      - RLlib: consumers/rllib.md
  - Algorithm: algorithm.md
  - Baselines:
      - Weighted QMIX: baselines/wqmix.md
      - COLA: baselines/cola.md
      - VMIX: baselines/vmix.md
      - RIIT: baselines/riit.md
      - ROMA: baselines/roma.md
      - RODE: baselines/rode.md
      - Adding an algorithm: baselines/adding.md
  - Results: results.md
  - Benchmarks: benchmarks.md
  - Cluster: cluster.md
  - API reference:
      - cmarl_envs: api/cmarl_envs.md
      - caid_algo: api/caid_algo.md
