"""The package's layout: every module imports, every package installs, and imports form no cycle."""
import ast
import configparser
import importlib
import pkgutil
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the installed top-level packages (setup.cfg's package_dir maps tasks/, algorithms/ and benchmarks/ into vitacbullet)
ROOTS = ("vitacbullet", "vitacbullet.tasks", "vitacbullet.algorithms", "vitacbullet.benchmarks")


def _modules() -> dict:
    """Every module of the installed package: name -> source file."""
    out = {}
    for root in ROOTS:
        pkg = importlib.import_module(root)
        out[root] = Path(pkg.__file__)
        for info in pkgutil.walk_packages(pkg.__path__, root + "."):
            spec = importlib.util.find_spec(info.name)
            out[info.name] = Path(spec.origin)
    return out


def _imports(source: Path) -> list:
    """The vitacbullet modules a file imports anywhere (module level or inside functions)."""
    names = []
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names += [a.name for a in node.names]
    return [n for n in names if n.startswith("vitacbullet")]


def _group(module: str) -> str:
    """The package a module belongs to for the package-level check: vitacbullet.<x>, and each policy family
    (vitacbullet.algorithms.<family>) on its own."""
    parts = module.split(".")
    return ".".join(parts[:3] if parts[1] == "algorithms" and len(parts) > 2 else parts[:2])


def _cycles(graph: dict) -> list:
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in list(graph):
        if v not in index:
            visit(v)
    return out


def _graphs():
    mods = _modules()
    by_module, by_package = defaultdict(set), defaultdict(set)
    for name, source in mods.items():
        for target in _imports(source):
            # a package's own __init__ and its parents are not dependencies of the package's modules
            if target not in mods or target == name or name.startswith(target + "."):
                continue
            by_module[name].add(target)
            a, b = _group(name), _group(target)
            if a != b and b != "vitacbullet":
                by_package[a].add(b)
    return mods, by_module, by_package


def test_every_module_of_the_installed_package_imports():
    mods = _modules()
    assert len(mods) > 60 and "vitacbullet.algorithms.vitacmotor.mot" in mods
    for name in mods:
        importlib.import_module(name)


def test_no_import_cycle_between_modules_or_packages():
    _, by_module, by_package = _graphs()
    assert _cycles(by_package) == []
    assert _cycles(by_module) == []


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_every_source_folder_is_an_installed_package():
    """setup.cfg lists packages explicitly (its package_dir mapping needs it): a folder left out would
    be missing from a non-editable install."""
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    listed = set(cfg["options"]["packages"].split())
    mapped = {"vitacbullet": "vitacbullet", "tasks": "vitacbullet.tasks", "algorithms": "vitacbullet.algorithms",
              "benchmarks": "vitacbullet.benchmarks", "urdf": "vitacbullet.urdf"}
    found = set()
    for folder, name in mapped.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join([name, *rel.parts]))
    assert found == listed


def test_no_core_module_imports_a_study():
    """studies/ holds task-specific one-off scripts; nothing installed may depend on them."""
    offenders = []
    for name, source in _modules().items():
        for node in ast.walk(ast.parse(source.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "studies":
                offenders.append(name)
            elif isinstance(node, ast.Import) and any(a.name.split(".")[0] == "studies" for a in node.names):
                offenders.append(name)
    assert offenders == []
