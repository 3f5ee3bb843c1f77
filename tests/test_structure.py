"""The project's modules import each other without circles, and ship what a wheel needs."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import agents
import recon
import sonar_env

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("recon", "sonar_env", "agents")


def _module_graph() -> dict[str, set[str]]:
    """Module -> the project's modules it imports (packages' __init__ left out, as re-exports).

    Imports under ``if TYPE_CHECKING:`` and inside functions count too: a circle that only
    lazy imports keep from failing is still a circle of the design.
    """
    files = {
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): p
        for pkg in PACKAGES
        for p in (ROOT / pkg).rglob("*.py")
    }
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                base = (
                    node.module
                    if node.level == 0
                    else ".".join([*mod.split(".")[: -node.level], node.module])
                )
                deps.add(base)
                deps.update(f"{base}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[mod] = {d for d in deps if d in files and d != mod and files[d].name != "__init__.py"}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of any length, or None (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for root in sorted(graph):
        if root in state:
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            elif nxt not in state:
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


def test_no_two_modules_import_each_other() -> None:
    graph = _module_graph()
    pairs = sorted({tuple(sorted((a, b))) for a in graph for b in graph[a] if a in graph[b]})
    assert pairs == []


def test_no_import_cycle_of_any_length() -> None:
    assert _cycle(_module_graph()) is None


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize("pkg", [recon, sonar_env, agents])
def test_packages_have_a_version_and_are_typed(pkg: object) -> None:
    version = getattr(pkg, "__version__", None)
    assert isinstance(version, str) and version[0].isdigit()
    assert (Path(pkg.__file__).parent / "py.typed").exists()  # type: ignore[attr-defined]


def test_the_license_is_shipped() -> None:
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "sonar-env contributors" in text
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'license-files = ["LICENSE"]' in pyproject
