# The documentation: `mkdocs build --strict` (warnings are errors; tests/swarm/test_docs.py runs it) writes site/,
# `mkdocs serve` shows it while it is edited. Pages are docs/*.md; the API reference comes from the docstrings.
site_name: gridswarm
site_description: Multi-agent networked control of microgrids, TCLs and generators, one process per agent over Eclipse Zenoh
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
  - User guide (Python): guide.md
  - API reference: api.md
  - Design:
      - Architecture: architecture.md
      - How the code is written: style.md
      - Scale limits: scale.md
      - Docker: docker.md
      - Real network: net.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            docstring_style: google
            filters: ["!^_"]
validation:
  nav:
    omitted_files: warn
  links:
    not_found: warn
    anchors: warn
