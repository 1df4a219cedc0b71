# conda alternative to the README's pip quick start:
#   conda env create -f environment.yml && conda activate pdlib
name: pdlib
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e .[dev]
