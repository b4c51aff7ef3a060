site_name: hyperdrive
site_description: Field calibration of snapshot hyperspectral cameras with an on-board spectrometer, and terrain inference
repo_name: hyperdrive
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/cli_reference.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.suggest

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Tutorials:
      - tutorials/index.md
      - The demo: tutorials/demo.md
      - "A first calibration: from simulation to terrain maps": tutorials/first-calibration.md
  - How-to guides:
      - how-to/index.md
      - Record and build a campaign: how-to/build-campaign.md
      - Train and evaluate white models: how-to/train-evaluate.md
      - Calibrate a recording or a bag: how-to/calibrate-bag.md
      - Stream on the robot: how-to/stream.md
      - Run on Dask: how-to/dask.md
      - Add a white model: how-to/add-white-model.md
      - Soil moisture: how-to/soil-moisture.md
  - Reference:
      - reference/index.md
      - Command line: reference/cli.md
      - File formats: reference/file-formats.md
      - Simulated dataset layout: reference/dataset-layout.md
      - Conventions: reference/conventions.md
      - Glossary: reference/glossary.md
      - Python API:
          - reference/api/index.md
          - hyperdrive: reference/api/hyperdrive.md
          - hyperdrive.calibration: reference/api/calibration.md
          - hyperdrive.calibration.models: reference/api/calibration-models.md
          - hyperdrive.sensors: reference/api/sensors.md
          - hyperdrive.evaluation: reference/api/evaluation.md
          - hyperdrive.io: reference/api/io.md
          - hyperdrive.registration: reference/api/registration.md
          - hyperdrive.terrain: reference/api/terrain.md
          - hyperdrive.simulation: reference/api/simulation.md
          - hyperdrive.pipeline.batch: reference/api/pipeline-batch.md
          - hyperdrive.pipeline.streaming: reference/api/pipeline-streaming.md
          - hyperdrive.pipeline.distributed: reference/api/pipeline-distributed.md
          - hyperdrive.demo: reference/api/demo.md
  - Explanation:
      - explanation/index.md
      - The paper's equations: explanation/equations.md
      - White-reference models: explanation/white-models.md
      - The MLP training engines: explanation/mlp-engines.md
      - Registration: explanation/registration.md
      - Simulation: explanation/simulation.md
      - Accuracy on held-out days: explanation/accuracy.md
      - "The tile on a moving robot: attitude (IMU) correction": explanation/tile-attitude.md
      - "A white under the whole sky: panel and tile": explanation/whole-sky.md
      - Reliability: explanation/reliability.md
      - Dependencies: explanation/dependencies.md
  - Benchmarks:
      - benchmarks/index.md
      - Scaling: benchmarks/scaling.md
      - Kernels: benchmarks/kernels.md
