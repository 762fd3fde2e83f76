site_name: jaxwalk
site_description: Periodic gaits of planar walking machines with force-based contact, thousands of rollouts at once in JAX
repo_name: jaxwalk
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide: guide.md
  - Your own walker: own-walker.md
  - The study's walkers:
      - Round-foot compass walker: walkers/compass.md
      - Flat-foot walker with compliant ankles: walkers/flatfoot.md
      - Kneed level walker: walkers/kneed.md
  - API reference:
      - Setup and configs: api/config.md
      - Models and physics: api/physics.md
      - Rollouts: api/rollouts.md
      - Studies: api/studies.md
      - Pictures: api/plots.md
      - Internals: api/internals.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            relative_crossrefs: true
            scoped_crossrefs: true
            heading_level: 3
            show_if_no_docstring: false
            filters: ["!^__"]
