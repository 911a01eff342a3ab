"""The three descriptions of the environment agree: pyproject.toml (ranges), requirements.lock
(exact tested versions) and environment.yml (conda-forge), and the running .venv is the lock."""

import re
import tomllib
from importlib import metadata
from pathlib import Path

import yaml
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

TOP = Path(__file__).resolve().parents[1]
# installed from PyPI in the conda environment too: the one OpenCV wheel; Cosmic Ray at the exact
# version whose mutants mutation/sample.txt names; pymavlink (its generated dialects) and evo as the
# wheels the pip environment is tested with; selenium, exact, as the client tested against Debian's
# chromium-driver (tests/test_notebook_sliders_browser.py); dask and distributed as those wheels too
# (conda-forge's dask is a metapackage of pandas, pyarrow, bokeh...); rosbags (rovlib.recordings.bags) as the
# wheel evo brings into the pip environment
PIP_ONLY = {"opencv-contrib-python-headless", "cosmic-ray", "pymavlink", "evo", "selenium",
            "dask", "distributed", "rosbags"}
NOT_IN_MAKE_TEST = {"mutation"}  # extras that `make test` does not install (`make mutation` does)


def declared(skip=()):
    project = tomllib.loads((TOP / "pyproject.toml").read_text())["project"]
    groups = [project["dependencies"],
              *(group for extra, group in project["optional-dependencies"].items()
                if extra not in skip)]
    return [Requirement(text) for group in groups for text in group]


def locked():
    pins = {}
    for line in (TOP / "requirements.lock").read_text().splitlines():
        if line and not line.startswith("#"):
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version
    return pins


def conda_environment():
    env = yaml.safe_load((TOP / "environment.yml").read_text())
    conda, pip = {}, {}
    for entry in env["dependencies"]:
        if isinstance(entry, dict):
            for line in entry["pip"]:
                if "==" in line:
                    name, version = line.split("==")
                    pip[canonicalize_name(name)] = version
        else:
            name, _, version = entry.partition("=")
            conda[canonicalize_name(name)] = version
    return env, conda, pip


def test_lock_pins_every_declared_dependency_within_its_range():
    pins = locked()
    for requirement in declared():
        name = canonicalize_name(requirement.name)
        assert name in pins, f"{name} is declared in pyproject.toml but not pinned"
        assert Version(pins[name]) in requirement.specifier, \
            f"{name}=={pins[name]} is outside pyproject's {requirement.specifier}"


def test_environment_yml_matches_pyproject_and_lock():
    env, conda, pip = conda_environment()
    assert env["channels"] == ["conda-forge"]
    assert conda["python"] == "3.11"
    pins = locked()
    for requirement in declared():
        name = canonicalize_name(requirement.name)
        where = pip if name in PIP_ONLY else conda
        assert name in where, f"{name} is in pyproject.toml but not in environment.yml"
        assert where[name] == pins[name], f"environment.yml has {name}={where[name]}, " \
                                          f"the lock {pins[name]}"
    extra = set(conda) - {"python", "pip"} - {canonicalize_name(r.name) for r in declared()}
    assert not extra, f"environment.yml lists packages pyproject.toml does not declare: {extra}"


def test_running_environment_is_the_lock():
    pins = locked()
    required = {canonicalize_name(r.name) for r in declared(skip=NOT_IN_MAKE_TEST)}
    for requirement in declared():
        name = canonicalize_name(requirement.name)
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            if name in required:
                raise
            continue  # an extra that this .venv was not given
        assert installed == pins[name], f"{name} in .venv differs from the lock"


def test_one_opencv_wheel_only():
    installed = {canonicalize_name(d.metadata["Name"]) for d in metadata.distributions()}
    opencv = {n for n in installed if re.fullmatch(r"opencv(-contrib)?-python(-headless)?", n)}
    assert opencv == {"opencv-contrib-python-headless"}
