# the documentation site: `.venv/bin/mkdocs build` (strict: a broken link or reference fails) -> .site/
site_name: jamstress
site_description: Protocol-controlled DEM compression of frictional disks and the stress correlations of their packings
docs_dir: docs
site_dir: .site
strict: true
use_directory_urls: false  # the built site opens from the file system as well
theme:
  name: material
  font: false  # no web fonts: the site needs no network
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Physics conventions: physics.md
  - Tutorial: tutorial.md
  - Guides:
      - Damping families: damping.md
      - Pure shear: shear.md
      - Calibration of the model: calibration.md
      - Photoelastic images: photoelastic.md
      - Experimental input: experimental_schema.md
      - HDF5 schema: hdf5_schema.md
  - Results:
      - Scaling campaign: scaling.md
      - "Fidelity campaign: φ_J(μ)": fidelity.md
      - Restitution against impact speed: restitution.md
      - "Pure shear: stress–strain and directions": shear_results.md
      - Benchmarks: benchmarks.md
  - API reference:
      - api/index.md
      - Packings and the model: api/core.md
      - Protocols: api/protocols.md
      - Stress analysis: api/stress.md
      - Input and output: api/io.md
      - Photoelastic: api/photoelastic.md
      - Ensembles and backends: api/ensembles.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.highlight
  - pymdownx.superfences
