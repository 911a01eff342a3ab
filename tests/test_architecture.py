"""The package reads in one look: at most 15 entries at the top of ``rovlib/``, one subpackage per
stage of the pipeline, each importing only the stages below it; the code meant for a real vehicle
does not depend on the simulator; and the package's modules import one another without a cycle.

``ALLOWED`` is the floor plan: each stage and the stages it may import (its own modules aside),
written from what the code imports (``import_graph``), and said again in the last paragraph of each
stage's ``__init__.py`` ("May import: ..."). ``EXCEPTIONS`` names the modules that may reach past
their stage's floor, and why.

The estimators (vision pipeline, comparison methods, filters), the controllers and what they share
with the simulator (kinematics, thruster allocation, the rig, the sensors' sample types, the vehicle
interface) must not import ``rovlib.sim`` — not at the top, not lazily inside a function, not
through another rovlib module. Checked on the source (``ast``), so an import inside a function that
no test happens to call is caught too, and once more by importing them in a fresh interpreter.
Nor may a module import, even lazily, a module that imports it back, directly or through others;
nor the simulator the ORB-SLAM3 clients.
"""

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rovlib"
MAX_TOP_ENTRIES = 15

# the code meant for a real vehicle, bottom up
REAL_STAGES = ("core", "calibration", "vision", "estimation", "control", "methods", "recordings",
               "live")
# each stage: the stages it may import, lazily or not (its own modules aside)
ALLOWED = {
    "core": set(),
    "calibration": {"core"},
    "vision": {"core", "calibration"},
    "estimation": {"core", "calibration", "vision"},
    # identification fits a hull to a flight's run log (recordings.runlog)
    "control": {"core", "recordings"},
    # the IMU methods are told the inertial unit's datasheet noise (estimation.imu_noise)
    "methods": {"core", "calibration", "vision", "estimation"},
    "recordings": {"core", "calibration"},
    "live": {"core", "calibration", "vision", "estimation", "control", "methods", "recordings"},
    "sim": {"core", "calibration", "control", "recordings"},
    "studies": set(REAL_STAGES) | {"sim"},
    "cli": set(REAL_STAGES) | {"sim", "studies"},
}
# (module, stage): a module that may import a stage past its own stage's floor, and why
EXCEPTIONS = {
    # loop.run flies a scenario in the simulator: it loads rovlib.sim inside the function, never
    # at the top (tests/test_real_run_imports.py)
    ("rovlib.live.loop", "sim"): "run() loads the simulator lazily",
    # the ORB-SLAM3 peer's vocabulary is trained on rendered frames, also for a real vehicle
    ("rovlib.live.piloting", "sim"): "with_peer_vocabulary() loads the training frames lazily",
    # LoopSettings.rig is the simulated rig: its type, under TYPE_CHECKING only
    ("rovlib.live.loop_settings", "sim"): "the type of LoopSettings.rig, for type checkers",
}


def stage_of(module: str) -> str | None:
    """The stage ``module`` belongs to (``rovlib.vision.pipeline`` -> ``vision``); None for the
    package itself and ``rovlib.__main__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] != "__main__" else None


def stage_modules(*stages: str) -> list[str]:
    return sorted(module for module in package_modules() if stage_of(module) in stages)


def module_path(module: str) -> Path:
    path = ROOT.joinpath(*module.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def imported_modules(module: str) -> set[str]:
    """Every module ``module`` imports anywhere in its source (top level or inside functions),
    relative imports resolved, ``from package import name`` counted as ``package.name`` too, and
    ``importlib.import_module("...")`` / ``__import__("...")`` with a literal name."""
    path = module_path(module)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            found.add(source)
            found.update(f"{source}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Call) and node.args and \
                isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            name = getattr(node.func, "attr", getattr(node.func, "id", ""))
            if name in ("import_module", "__import__"):
                found.add(node.args[0].value)
    return found


def is_simulator(module: str) -> bool:
    return module == "rovlib.sim" or module.startswith("rovlib.sim.")


def rovlib_module(name: str) -> str | None:
    """``name`` if it is a module of this package (not a function imported from one)."""
    if not (name == "rovlib" or name.startswith("rovlib.")):
        return None
    return name if module_path(name).exists() else None


def package_modules() -> list[str]:
    """Every module of the package (``rovlib/**/*.py``), by dotted name."""
    return [".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            for path in sorted(PACKAGE.rglob("*.py"))]


# every module of the real-vehicle stages, but for the exceptions that may load the simulator
REAL_VEHICLE_MODULES = [module for module in stage_modules(*REAL_STAGES)
                        if (module, "sim") not in EXCEPTIONS]
# and every one of them, the exceptions too, loads no simulator module when imported


@pytest.mark.parametrize("module", REAL_VEHICLE_MODULES)
def test_does_not_import_the_simulator(module):
    direct = sorted(m for m in imported_modules(module) if is_simulator(m))
    assert not direct, f"{module} imports {', '.join(direct)}"
    # nor through another rovlib module: follow the package's own imports
    seen, todo, via = {module}, [module], {}
    while todo:
        current = todo.pop()
        for name in imported_modules(current):
            if is_simulator(name):
                chain = [name, current]
                while chain[-1] != module:
                    chain.append(via[chain[-1]])
                pytest.fail(f"{module} reaches the simulator: {' <- '.join(chain)}")
            target = rovlib_module(name)
            if target is not None and target not in seen:
                seen.add(target)
                via[target] = current
                todo.append(target)


def test_the_check_sees_lazy_and_relative_imports(tmp_path, monkeypatch):
    fake = tmp_path / "rovlib" / "methods"
    fake.mkdir(parents=True)
    (fake / "lazy.py").write_text("def f():\n    from rovlib.sim import vehicle\n")
    (fake / "relative.py").write_text("from ..sim.camera import Mount\n")
    (fake / "dynamic.py").write_text("import importlib\nimportlib.import_module('rovlib.sim.x')\n")
    (fake / "package.py").write_text("from rovlib import sim\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    for name in ("lazy", "relative", "dynamic", "package"):
        assert any(is_simulator(m) for m in imported_modules(f"rovlib.methods.{name}")), name


@pytest.mark.slow
def test_importing_them_loads_no_simulator_module():
    code = ("import importlib, sys\n"
            f"for name in {stage_modules(*REAL_STAGES)!r}:\n"
            "    importlib.import_module(name)\n"
            "print(' '.join(sorted(m for m in sys.modules if m == 'rovlib.sim' "
            "or m.startswith('rovlib.sim.'))))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "", f"loaded: {result.stdout.strip()}"


def test_no_rovlib_module_imports_the_gpl_peer():
    """ORB-SLAM3 is GPL-3.0: only peers/orbslam3/ imports pyorbslam3, run as another process."""
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        if any(name == "pyorbslam3" or name.startswith(("pyorbslam3.", "peers"))
               for name in imported_modules(module)):
            offenders.append(module)
    assert not offenders, f"imports the GPL peer: {offenders}"


def import_graph() -> dict[str, set[str]]:
    """Each module of the package: the modules of the package it imports anywhere."""
    return {module: {target for name in imported_modules(module)
                     if (target := rovlib_module(name)) is not None and target != module}
            for module in package_modules()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, ..., a], or None (depth-first search, no recursion)."""
    state = {}  # absent: not seen; 1: on the current path; 2: done
    for start in sorted(graph):
        if start in state:
            continue
        path, todo = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while todo:
            target = next(todo[-1], None)
            if target is None:
                state[path.pop()] = 2
                todo.pop()
            elif state.get(target) == 1:
                return path[path.index(target):] + [target]
            elif target not in state:
                state[target] = 1
                path.append(target)
                todo.append(iter(sorted(graph.get(target, ()))))
    return None


def test_no_import_cycle_between_the_package_modules():
    cycle = find_cycle(import_graph())
    assert cycle is None, f"import cycle: {' -> '.join(cycle)}"


def test_the_cycle_check_finds_a_lazy_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]


def test_the_simulator_does_not_import_the_orbslam3_clients():
    clients = ("rovlib.methods.orbslam3", "rovlib.methods.orbslam3_mono")
    offenders = {module: sorted(targets.intersection(clients))
                 for module, targets in import_graph().items()
                 if is_simulator(module) and targets.intersection(clients)}
    assert not offenders, f"the simulator imports an ORB-SLAM3 client: {offenders}"


def test_the_top_of_the_package_reads_in_one_look():
    entries = sorted(p.name for p in PACKAGE.iterdir() if p.name != "__pycache__")
    assert len(entries) <= MAX_TOP_ENTRIES, f"{len(entries)} entries at the top of rovlib/: {entries}"
    modules = [name for name in entries if name.endswith(".py")]
    assert modules == ["__init__.py", "__main__.py"], f"modules outside a stage: {modules}"
    assert set(entries) - set(modules) == set(ALLOWED), "every subpackage is a stage of ALLOWED"


@pytest.mark.parametrize("stage", sorted(ALLOWED))
def test_each_stage_says_its_job_and_what_it_may_import(stage):
    doc = ast.get_docstring(ast.parse((PACKAGE / stage / "__init__.py").read_text())) or ""
    assert len(doc.split("\n\n")) >= 2, f"rovlib.{stage}'s docstring does not say its job"
    said = re.search(r"May import: ([^.;(]*)", doc)
    assert said, f"rovlib.{stage}'s docstring does not say what it may import (May import: ...)"
    text = said.group(1).replace("\n", " ").strip()
    if text.startswith("anything of rovlib"):
        named = set(ALLOWED) - {stage} - set(re.findall(r"but (\w+)", text))
    elif text.startswith("nothing"):
        named = set()
    else:
        named = {name.strip() for name in text.split(",") if name.strip()}
    assert named == ALLOWED[stage], (f"rovlib.{stage}'s docstring says it may import "
                                     f"{sorted(named)}, ALLOWED says {sorted(ALLOWED[stage])}")


def test_every_module_imports_only_the_stages_below_it():
    """Every module, every import (top level, in a function, relative, ``import_module``)."""
    wrong = []
    for module, targets in import_graph().items():
        stage = stage_of(module)
        for target in sorted(targets):
            other = stage_of(target)
            if module == "rovlib.__main__":
                allowed = other == "cli"
            elif other is None or other == stage:
                allowed = True
            elif stage is None:  # the package's __init__: RovlibError at the top
                allowed = other == "core"
            else:
                allowed = other in ALLOWED[stage] or (module, other) in EXCEPTIONS
            if not allowed:
                wrong.append(f"{module} -> {target}")
    assert not wrong, "imports past the stage's floor (ALLOWED):\n" + "\n".join(wrong)


def test_the_exceptions_are_still_needed():
    graph = import_graph()
    stale = [f"{module} -> {stage}" for module, stage in EXCEPTIONS
             if not any(stage_of(target) == stage for target in graph[module])]
    assert not stale, f"EXCEPTIONS lists imports the code no longer makes: {stale}"


def test_the_floor_check_sees_a_wrong_edge(tmp_path, monkeypatch):
    for stage in ALLOWED:
        (tmp_path / "rovlib" / stage).mkdir(parents=True)
        (tmp_path / "rovlib" / stage / "__init__.py").write_text("")
    (tmp_path / "rovlib" / "__init__.py").write_text("")
    (tmp_path / "rovlib" / "core" / "low.py").write_text(
        "def f():\n    from rovlib.vision import high\n")
    (tmp_path / "rovlib" / "vision" / "high.py").write_text("from rovlib.core import low\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path / "rovlib")
    with pytest.raises(AssertionError, match="rovlib.core.low -> rovlib.vision.high"):
        test_every_module_imports_only_the_stages_below_it()
