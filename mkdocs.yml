site_name: jaxstrain
site_description: Mechanical strain between surfaces in 3D, strain-relaxed correspondence and strain-based shape similarity, in JAX.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - toc.follow
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/weather-sunny
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
  nav:
    omitted_files: warn
    not_found: warn

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # Run `mkdocs build` from the repository root: the package is read from its source.
          paths: [.]
          options:
            # The docstrings are Markdown with **Arguments:** / **Returns:** sections:
            # render them as they are, without a docstring-style parser.
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_root_toc_entry: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
            show_bases: false
            show_if_no_docstring: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions: conventions.md
  - Guide:
      - Strain: strain.md
      - Relaxation: relaxation.md
      - Meshes and parameterisation: meshes.md
      - Closed surfaces (the sphere): closed-surfaces.md
      - Similarity and Dask: similarity.md
      - Sequences of surfaces: sequences.md
      - Differentiability: differentiability.md
      - Command line: cli.md
  - Benchmarks:
      - Summary: benchmarks.md
      - Full results: benchmark-results.md
  - Validation: validation.md
  - Algorithm notes: algorithm.md
  - API:
      - Surfaces: api-surfaces.md
      - Strain: api-strain.md
      - Relaxation: api-relax.md
      - Meshes: api-meshes.md
      - Similarity and gradients: api-similarity.md
      - Sequences: api-sequences.md
      - Utilities: api-utilities.md
  - How to cite: citing.md
  - Data licence: data-licence.md
