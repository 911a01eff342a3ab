# Conda users: the same environment as requirements.lock, from conda-forge.
#   conda env create -f environment.yml && conda activate rovlib
# OpenCV comes from PyPI (the opencv-contrib-python-headless wheel the pip environment uses), so
# both environments run the same OpenCV build; so does Cosmic Ray (the `mutation` extra, for
# `python mutation/run.py run`), at the exact version whose mutants mutation/sample.txt names; and
# pymavlink, evo, rosbags and selenium (the browser test of notebook 05's sliders), pinned as in
# requirements.lock; and dask and distributed, the same wheels as the pip environment (conda-forge's
# dask is a metapackage that brings pandas, pyarrow and bokeh, which rovlib does not use).
# tests/test_environment.py keeps this file in step with pyproject.toml and requirements.lock.
name: rovlib
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - numpy=2.4.6
  - scipy=1.17.1
  - matplotlib=3.11.2
  - scikit-fuzzy=0.5.0
  - networkx=3.6.1
  - filterpy=2.0.0
  - joblib=1.6.0
  - tqdm=4.70.1
  - jupyterlab=4.6.7
  - ipykernel=6.29.5
  - ipywidgets=8.1.9
  - nbconvert=7.18.0
  - nbclient=0.11.0
  - psutil=7.2.2
  - pytest=9.2.0
  - pytest-xdist=3.8.0
  - hypothesis=6.177.1
  - nbval=0.11.0
  - ruff=0.17.8
  - pyyaml=6.0.4
  - pillow=13.0.0
  - pip:
      - opencv-contrib-python-headless==5.1.0.95
      - cosmic-ray==8.7.0
      - pymavlink==2.4.50
      - evo==1.38.1
      - rosbags==0.11.9
      - selenium==4.51.0
      - dask==2026.11.0
      - distributed==2026.11.0
      - -e .
