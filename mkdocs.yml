site_name: jaxstrain
site_description: Mechanical strain between surfaces in 3D, strain-relaxed correspondence and strain-based shape similarity, in JAX.
docs_dir: docs
strict: true
# page.html rather than page/index.html: the built site also works opened from disk (file://)
use_directory_urls: false
# files written by scripts and included into pages (pymdownx.snippets), not pages themselves
exclude_docs: |
  generated/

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
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

# math: pymdownx.arithmatex marks $...$ and $$...$$, KaTeX (vendored in docs/javascripts/katex,
# so the site renders offline and from file://) renders it in the browser
extra_javascript:
  - javascripts/katex/katex.min.js
  - javascripts/katex/contrib/auto-render.min.js
  - javascripts/katex.js
extra_css:
  - javascripts/katex/katex.min.css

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
  # The notebooks (stored without outputs) are executed when the site is built, so their pages
  # show the figures and numbers; `docs/notebooks` is a link to `notebooks/`.
  # JAXSTRAIN_DOCS_EXECUTE=false builds them as stored (tests/docs/test_docs.py does: the test
  # suite runs the notebooks itself). Leave MPLBACKEND unset when building: with Agg the
  # kernel shows no figures (plt.show draws nothing).
  - mkdocs-jupyter:
      execute: !ENV [JAXSTRAIN_DOCS_EXECUTE, true]
      allow_errors: false
      kernel_name: python3
      include_source: true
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
            line_length: 88  # signatures wrapped (formatted by ruff, of the docs extra)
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
      - Domains (square, strip, sphere): domains.md
      - Similarity and Dask: similarity.md
      - Sequences of surfaces: sequences.md
      - Differentiability: differentiability.md
      - Command line: cli.md
  - Benchmarks:
      - Summary: benchmarks.md
      - Full results: benchmark-results.md
  - Notebooks:
      - Strain on analytic surfaces: notebooks/01_strain_on_analytic_surfaces.ipynb
      - Relaxation (Figs. 8 to 10): notebooks/02_relaxation_figs_8_to_10.ipynb
      - A real heart: notebooks/03_real_heart.ipynb
      - Fitting a shape parameter: notebooks/04_fit_shape_parameter.ipynb
      - Closed surfaces: notebooks/05_closed_surfaces.ipynb
      - A heart beat: notebooks/06_heart_beat.ipynb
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
