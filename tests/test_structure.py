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


# ---------------------------------------------------------------------- the layers
#: Each package's layer: a module imports only from its own layer or lower ones. The top-level
#: modules of sonar_env (geometry, scene, robot, errors, ...) are the foundation of the rest.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("recon",),
    ("sonar_env",),  # sonar_env's top-level modules
    ("sonar_env.acoustics",),
    ("sonar_env.backends", "sonar_env.board", "sonar_env.motion"),
    ("sonar_env.sensing", "sonar_env.perception"),
    ("sonar_env.tasks",),
    ("sonar_env.integrations", "sonar_env.experiments"),
    ("sonar_env.envs",),
    ("agents",),
    ("sonar_env.cli",),
)


def _layer(module: str) -> int:
    """The layer of a module: the deepest package prefix that LAYERS names."""
    best, depth = -1, -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and name.count(".") > depth:
                best, depth = i, name.count(".")
    assert best >= 0, f"{module} is in no layer: add its package to LAYERS"
    return best


def test_every_import_runs_down_the_layers() -> None:
    graph = _module_graph()
    upward = sorted(
        f"{a} (layer {_layer(a)}) imports {b} (layer {_layer(b)})"
        for a in graph
        # a package's __init__ re-exports what its modules define, from any layer
        if not (ROOT / a.replace(".", "/") / "__init__.py").exists()
        for b in graph[a]
        if _layer(b) > _layer(a)
    )
    assert upward == []


def test_the_layer_check_catches_an_upward_import() -> None:
    assert _layer("sonar_env.backends.replay") < _layer("sonar_env.sensing.model")
    assert _layer("sonar_env.geometry") < _layer("sonar_env.acoustics.rig")
    assert _layer("agents.benchmark") < _layer("sonar_env.cli.train")


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}
    return out


def _package_files() -> dict[str, Path]:
    return {
        p.relative_to(ROOT).as_posix(): p
        for pkg in (*PACKAGES, "examples")
        for p in (ROOT / pkg).rglob("*.py")
    }


def test_only_the_cli_imports_agents() -> None:
    bad = sorted(
        rel
        for rel, p in _package_files().items()
        if rel.startswith("sonar_env/")
        and not rel.startswith("sonar_env/cli/")
        and any(m == "agents" or m.startswith("agents.") for m in _imports(p))
    )
    assert bad == []


def test_v0_is_fenced() -> None:
    """Nothing but v0 itself, the CLI and the packages' registries imports the v0 folders."""
    inside = ("sonar_env/envs/v0/", "agents/v0/", "sonar_env/cli/", "tests/")
    registries = {"sonar_env/envs/__init__.py", "agents/__init__.py"}
    bad = sorted(
        rel
        for rel, p in _package_files().items()
        if not rel.startswith(inside)
        and rel not in registries
        and any(m.startswith(("sonar_env.envs.v0", "agents.v0")) for m in _imports(p))
    )
    assert bad == []


def private_reads() -> list[str]:
    """Every ``X._name`` in the packages where X is not self, cls or super(): reach into
    another object's private state (the count of ../shared/acceptance/private_reads.py)."""
    found = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if not isinstance(node, ast.Attribute) or not node.attr.startswith("_"):
                    continue
                if node.attr.startswith("__"):
                    continue
                v = node.value
                if isinstance(v, ast.Name) and v.id in ("self", "cls"):
                    continue
                if isinstance(v, ast.Call) and getattr(v.func, "id", None) == "super":
                    continue
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} .{node.attr}")
    return found


#: Cross-object reads of a private attribute allowed: a new one needs a public accessor.
MAX_PRIVATE_READS = 0


def test_no_module_reads_another_objects_private_state() -> None:
    reads = private_reads()
    assert len(reads) <= MAX_PRIVATE_READS, reads
