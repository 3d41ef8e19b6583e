"""The package layout's rules, read from the source (issue 11): who may import whom, and package.xml.

* ``ftquad_msgs_py`` (the contract) imports neither ``ftquad_sim`` nor ``ftquad_control``;
  ``ftquad_sim`` (the simulated world) imports nothing of ``ftquad_control``.
* No two modules of the project import each other, directly or round a loop (imports inside
  functions count: they are how the old ``compiled/api.py`` ↔ ``path_follower.py`` loop hid).
* Every package.xml declares what its code imports (PyPI-only modules are named in a comment).
* The old import path ``ftquad_sim.bag_loader.load_bag`` still works, with a DeprecationWarning.
"""

from __future__ import annotations

import ast
import sys
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ftquad_msgs_py", "ftquad_sim", "ftquad_control")
#: Imported module → the package.xml dependency that provides it.
ROS_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "sympy": "python3-sympy",
            "matplotlib": "python3-matplotlib", "zstandard": "python3-zstandard", "lz4": "python3-lz4"}
#: PyPI-only modules: not rosdep keys, named in a package.xml comment instead.
PYPI_ONLY = {"mcap": "mcap", "mcap_ros2": "mcap-ros2-support", "numba": "numba", "distributed": "distributed"}


def modules(package: str) -> dict[str, Path]:
    """Dotted module name → file, for every module of ``package``."""
    base = ROOT / package
    out = {}
    for path in sorted((base / package).rglob("*.py")):
        parts = list(path.relative_to(base).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imports(name: str, path: Path) -> set[str]:
    """Absolute names ``path`` (module ``name``) imports anywhere in its code."""
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            found.add(target)
            found.update(f"{target}.{alias.name}" for alias in node.names)  # `from pkg import module`
    return found


ALL = {name: path for pkg in PACKAGES for name, path in modules(pkg).items()}


def project_edges() -> dict[str, set[str]]:
    edges = {}
    for name, path in ALL.items():
        targets = set()
        for imported in imports(name, path):
            # the longest project module that the imported name is, or is inside
            parts = imported.split(".")
            for k in range(len(parts), 0, -1):
                candidate = ".".join(parts[:k])
                if candidate in ALL:
                    if candidate != name:
                        targets.add(candidate)
                    break
        edges[name] = targets
    return edges


def test_the_contract_and_the_world_import_nothing_above_them():
    edges = project_edges()
    for name, targets in edges.items():
        top = name.split(".")[0]
        above = {"ftquad_msgs_py": ("ftquad_sim", "ftquad_control"), "ftquad_sim": ("ftquad_control",)}.get(top, ())
        bad = sorted(t for t in targets if t.split(".")[0] in above)
        assert not bad, f"{name} imports {bad}"


def test_no_two_modules_import_each_other():
    edges = project_edges()
    # a package's __init__ re-exporting its modules is a face, not a dependency loop
    faces = {n for n, p in ALL.items() if p.name == "__init__.py"}
    graph = {n: {t for t in ts if t not in faces} for n, ts in edges.items() if n not in faces}
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"modules importing each other: {cycles}"
    assert "ftquad_control.follower.command" in graph["ftquad_control.compiled.api"]  # the loop, opened


@pytest.mark.parametrize("package", PACKAGES)
def test_every_package_xml_declares_what_its_code_imports(package):
    xml_text = (ROOT / package / "package.xml").read_text()
    declared = {e.text for e in ET.fromstring(xml_text).iter() if e.tag.endswith("depend")}
    stdlib = set(sys.stdlib_module_names)
    used = set()
    for name, path in modules(package).items():
        used.update(i.split(".")[0] for i in imports(name, path))
    used -= stdlib | {package, "__future__"}
    missing = []
    for top in sorted(used):
        if top in PYPI_ONLY:
            if PYPI_ONLY[top] not in xml_text:
                missing.append(f"{top} (PyPI-only: name {PYPI_ONLY[top]} in a comment)")
        elif ROS_KEYS.get(top, top) not in declared:
            missing.append(top)
    assert not missing, f"{package}/package.xml does not declare: {missing}"


def test_the_documented_bag_loader_path_still_works_with_a_deprecation_warning():
    sys.modules.pop("ftquad_sim.bag_loader", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from ftquad_sim.bag_loader import load_bag
    from ftquad_msgs_py.bag.loader import load_bag as current

    assert load_bag is current
    assert any(issubclass(w.category, DeprecationWarning) and "ftquad_msgs_py.bag.loader" in str(w.message)
               for w in caught)
