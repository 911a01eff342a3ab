"""The code meant for a real vehicle does not depend on the simulator, and the package's modules
import one another without a cycle.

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
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rovlib"

REAL_VEHICLE_MODULES = sorted(
    [f"rovlib.{name}" for name in ("motion", "stereo", "tracking", "pipeline", "filters", "fuzzy",
                                   "control", "rovlib_control", "odometry", "features", "enhance",
                                   "calibration",
                                   "calibration_io", "calibration_checks",
                                   # what they share with the simulator
                                   "kinematics", "allocation", "rig", "measurements", "vehicles",
                                   "errors", "geometry", "config", "images", "gyro",
                                   # the IMU's datasheet noise the methods are told
                                   "imu_noise",
                                   # the ORB-SLAM3 peer's clients, ArduSub over MAVLink
                                   "orbslam3", "orbslam3_mono", "mavlink", "mavlink_sensor",
                                   # real recordings in: bags, KITTI and EuRoC folders
                                   "bags", "datasets", "sequences",
                                   # the plant model a controller is given, the missions a
                                   # real vehicle flies
                                   "vehicle_model", "missions", "tables",
                                   # a user's hull from their logs
                                   "identification")]
    + [f"rovlib.baselines.{path.stem}" for path in (PACKAGE / "baselines").glob("*.py")
       if path.stem != "__init__"])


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
    fake = tmp_path / "rovlib" / "baselines"
    fake.mkdir(parents=True)
    (fake / "lazy.py").write_text("def f():\n    from rovlib.sim import vehicle\n")
    (fake / "relative.py").write_text("from ..sim.camera import Mount\n")
    (fake / "dynamic.py").write_text("import importlib\nimportlib.import_module('rovlib.sim.x')\n")
    (fake / "package.py").write_text("from rovlib import sim\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    for name in ("lazy", "relative", "dynamic", "package"):
        assert any(is_simulator(m) for m in imported_modules(f"rovlib.baselines.{name}")), name


@pytest.mark.slow
def test_importing_them_loads_no_simulator_module():
    code = ("import importlib, sys\n"
            f"for name in {REAL_VEHICLE_MODULES!r}:\n"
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


def package_modules() -> list[str]:
    """Every module of the package (``rovlib/**/*.py``), by dotted name."""
    return [".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
            for path in sorted(PACKAGE.rglob("*.py"))]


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
    clients = ("rovlib.orbslam3", "rovlib.orbslam3_mono")
    offenders = {module: sorted(targets.intersection(clients))
                 for module, targets in import_graph().items()
                 if is_simulator(module) and targets.intersection(clients)}
    assert not offenders, f"the simulator imports an ORB-SLAM3 client: {offenders}"
