"""The import graph keeps the architecture's rules (GUIDE.md "Style"; issues 19 and 20).

Parsed with ``ast`` (nothing is imported); every ``import`` and ``from ... import`` counts, also
the ones inside functions. Imports by name at run time (``importlib.import_module``: the
launcher's ``services.<name>.node``, the lazy commands of ``teleop``) are not seen here.

- a service imports only ``common``, ``schemas`` and itself: services stand side by side;
- ``sim`` (the simulated world) imports only ``common``, ``schemas`` and itself, and no service
  imports ``sim``: the world and the estimator are strangers;
- ``common`` and ``schemas`` import no service, ``sim`` or ``teleop``;
- ``teleop`` imports a service only through its package (``services.X``), whose ``__all__``
  names the imported name;
- no import cycles between the top-level units (``common``, ``schemas``, ``sim``, ``teleop``,
  ``deploy`` and each ``services.X``).
"""

from __future__ import annotations

import ast
import importlib
from collections import defaultdict
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
FIRST_PARTY = ("common", "schemas", "services", "sim", "teleop", "deploy")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(imported module, names taken from it) of every import statement in ``path``."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((target, [alias.name for alias in node.names]))
    return out


def _unit(module: str) -> str | None:
    """The top-level unit a first-party module belongs to (``services.X`` per service),
    else None."""
    parts = module.split(".")
    if parts[0] not in FIRST_PARTY:
        return None
    if parts[0] == "services" and len(parts) > 1:
        return f"services.{parts[1]}"
    return parts[0]


def _graph() -> dict[str, list[tuple[str, list[str]]]]:
    """Importer module -> its first-party imports."""
    graph = {}
    for top in FIRST_PARTY:
        for path in sorted((REPO / top).rglob("*.py")):
            graph[_module_name(path)] = [(m, names) for m, names in _imports(path) if _unit(m)]
    return graph


GRAPH = _graph()
SERVICES = sorted({_unit(m) for m in GRAPH if m.startswith("services.")})


def _violations(importers: str, allowed_units) -> list[str]:
    found = []
    for module, imports in GRAPH.items():
        if _unit(module) != importers and not (
            importers == "services" and module.startswith("services.")
        ):
            continue
        for target, _ in imports:
            own = _unit(module)
            if _unit(target) not in {*allowed_units, own}:
                found.append(f"{module} imports {target}")
    return found


def test_the_graph_sees_the_tree():
    assert len(SERVICES) >= 6 and "services.robot" in SERVICES
    assert "common.device" in [target for target, _ in GRAPH["common.device_node"]]


def test_services_import_only_common_schemas_and_themselves():
    assert _violations("services", {"common", "schemas"}) == []


def test_sim_imports_only_common_schemas_and_itself():
    assert _violations("sim", {"common", "schemas"}) == []


@pytest.mark.parametrize("lower", ["common", "schemas"])
def test_common_and_schemas_import_no_service_sim_or_teleop(lower):
    assert _violations(lower, {"common", "schemas"}) == []


def _public_api(service: str) -> set[str]:
    """The names in a service's ``__all__`` (imported: emg's names resolve lazily)."""
    module = importlib.import_module(service)
    assert hasattr(module, "__all__"), f"{service}/__init__.py has no __all__"
    return set(module.__all__)


@pytest.mark.parametrize("service", sorted(SERVICES))
def test_every_service_names_its_public_api(service):
    module = importlib.import_module(service)
    missing = {name for name in _public_api(service) if not hasattr(module, name)}
    assert not missing, f"{service}.__all__ names what it does not provide: {missing}"


def test_teleop_imports_services_only_through_their_public_api():
    found = []
    for module, imports in GRAPH.items():
        if _unit(module) != "teleop":
            continue
        for target, names in imports:
            unit = _unit(target)
            if not unit.startswith("services."):
                continue
            if target != unit:
                found.append(f"{module} imports {target} (use {unit})")
            elif missing := set(names) - _public_api(unit):
                found.append(f"{module} imports {sorted(missing)} from {unit}, not in its __all__")
    assert found == []


def test_no_import_cycles_between_units():
    edges = defaultdict(set)
    for module, imports in GRAPH.items():
        for target, _ in imports:
            if _unit(target) != _unit(module):
                edges[_unit(module)].add(_unit(target))

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            for nxt in edges[todo.pop()] - seen:
                if nxt == goal:
                    return True
                seen.add(nxt)
                todo.append(nxt)
        return False

    cycles = sorted(
        f"{a} -> {b} -> ... -> {a}" for a in list(edges) for b in edges[a] if reaches(b, a)
    )
    assert cycles == []
