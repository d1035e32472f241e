# The documentation site: `.venv/bin/mkdocs serve` (http://127.0.0.1:8000), or
# `.venv/bin/mkdocs build --strict` (the test suite builds it so, tests/test_docs.py).
site_name: HIL co-simulation of a hydraulic Stewart platform and a 2-DOF arm
site_description: FMU plants, a MicroLabBox stand-in, zenoh controllers, MCAP logs, rerun review, Ray campaigns
docs_dir: docs
strict: true
dev_addr: 127.0.0.1:8000

theme:
  name: material
  font: false  # the system's fonts: the site loads nothing but MathJax and mermaid from outside
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - toc.follow

# docs/hooks/reference.py fills the reference pages from the code (io_bridge.docs)
hooks:
  - docs/hooks/reference.py

exclude_docs: |
  hooks/
  __pycache__/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
      inline_syntax: [round]        # \( .. \) only: a $ in the text stays a $
      block_syntax: [dollar, square]
  - pymdownx.snippets:
      base_path: [docs/examples]
      check_paths: true
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - A controller of your own in Python: tutorials/python-controller.md
      - A controller in another language: tutorials/wire-controller.md
      - A campaign of many runs: tutorials/campaign.md
      - Reviewing a run: tutorials/reviewing-a-run.md
  - Guides:
      - Bring your own FMU: guides/own-fmu.md
      - Testing a controller: guides/testing.md
      - Working with a live run: guides/live.md
  - Models:
      - models/index.md
      - "Stewart platform: kinematics": models/stewart-kinematics.md
      - "Stewart platform: dynamics": models/stewart-dynamics.md
      - "Stewart platform: hydraulics": models/stewart-hydraulics.md
      - "Stewart platform: controllers and references": models/stewart-control.md
      - "Stewart platform: identification": models/stewart-identification.md
      - The MicroLabBox I/O chain: models/microlabbox.md
      - "The 2-DOF arm": models/arm.md
      - The plant FMUs and their solver: models/fmus.md
  - Results:
      - results/index.md
      - PI and computed torque: results/stewart.md
      - Computed torque beyond the thesis: results/stewart-beyond.md
      - Identification: results/identification.md
      - "The arm: robust designs": results/arm.md
      - Campaigns: results/campaigns.md
  - Reference:
      - Configuration: reference/configuration.md
      - Commands: reference/commands.md
      - Wire protocol: reference/wire-protocol.md
      - The run log: reference/log.md
  - Performance: performance.md
  - Reliability and security: reliability-security.md
  - Design: design.md
