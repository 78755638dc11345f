"""The layout's import rules (docs/design.md §2), read from the source with `ast`.

Every import counts: module level, inside functions and under TYPE_CHECKING. The layers, each
importing only those before it:

    errors, lazy_exports (and the package itself) < control < config < link, log < flight, campaign
    < analysis < cli

link and log are siblings and import neither each other, nor do flight and campaign. Only
`ude_offboard/flight/simulated.py` (a flight over loopback UDP) and `ude_offboard/campaign/
batch.py` (a campaign's in-process plant) import `sim_vehicle`, and `sim_vehicle` imports
only the control core, config and errors of `ude_offboard`. The one exception:
`ude_offboard/control/__init__.py` re-exports `load_params` from config for the fixed API.
No cycle between any two project modules. The control core imports no I/O: sockets, clocks,
files, threads, MAVLink or MCAP.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ude_offboard", "sim_vehicle")
RANKS = {
    "ude_offboard": 0,
    "ude_offboard.errors": 0,
    "ude_offboard.lazy_exports": 0,
    "ude_offboard.control": 1,
    "ude_offboard.config": 2,
    "ude_offboard.link": 3,
    "ude_offboard.log": 3,
    "ude_offboard.flight": 4,
    "ude_offboard.campaign": 4,
    "ude_offboard.analysis": 5,
    "ude_offboard.cli": 6,
}
SIM_IMPORTERS = ("ude_offboard.flight.simulated", "ude_offboard.campaign.batch")
SIM_MAY_IMPORT = ("ude_offboard.control", "ude_offboard.config", "ude_offboard.errors")
EXCEPTION = ("ude_offboard.control", "ude_offboard.config")
CONTROL_FORBIDDEN = {"socket", "time", "os", "pathlib", "io", "pymavlink", "mcap", "threading",
                     "asyncio", "subprocess", "select", "selectors", "shutil", "tempfile",
                     "multiprocessing", "datetime", "logging", "tomllib", "builtins", "signal",
                     "importlib"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            if "__pycache__" not in f.parts:
                out[module_name(f)] = f
    return out


MODULES = project_modules()


def _resolve(node: ast.ImportFrom, here: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = here.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(name: str, path: Path) -> list[tuple[str, int]]:
    """(imported module, line) for every import in the file, wherever it stands."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = _resolve(node, name, path.name == "__init__.py")
            for a in node.names:
                sub = f"{mod}.{a.name}"
                out.append((sub if sub in MODULES else mod, node.lineno))
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) == "__import__":
            out.append(("<__import__>", node.lineno))
    return out


def project_edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {m: set() for m in MODULES}
    for name, path in MODULES.items():
        for mod, _ in imports_of(name, path):
            target = _owner(mod)
            if target is not None and target != name:
                edges[name].add(target)
    return edges


def _owner(mod: str) -> str | None:
    """The project module an import names (a package's __init__ for a package)."""
    while mod and mod not in MODULES:
        mod = mod.rpartition(".")[0]
    return mod or None


def _layer(mod: str) -> str | None:
    """The layer a module of ude_offboard belongs to (the package's own __init__ only by
    name: a new top-level module has no layer until it is given one here)."""
    for prefix in sorted(RANKS, key=len, reverse=True):
        if mod == prefix or (mod.startswith(prefix + ".") and prefix != "ude_offboard"):
            return prefix
    return None


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_parser_sees_every_kind_of_import(tmp_path: Path) -> None:
    src = ROOT / "ude_offboard" / "control" / "__init__.py"
    found = {m for m, _ in imports_of("ude_offboard.control", src)}
    assert "ude_offboard.config" in found  # inside a function (the lazy re-export)
    assert "ude_offboard.control.cascade" in found  # module level, a submodule
    # A cycle the test must see: a <-> b through a function-level import.
    edges = {"a": {"b"}, "b": {"a"}, "c": {"a"}}
    assert cycles(edges) == [["a", "b"]]


def test_no_import_cycles() -> None:
    found = cycles(project_edges())
    assert not found, f"import cycles: {found}"


def test_every_arrow_points_down_the_layers() -> None:
    bad = []
    for name, targets in project_edges().items():
        if not name.startswith("ude_offboard"):
            continue
        here = _layer(name)
        for t in targets:
            if (name, t) == EXCEPTION or t.startswith("sim_vehicle"):
                continue
            there = _layer(t)
            if here is None or there is None:
                bad.append(f"{name} -> {t} (not in a layer)")
            elif here != there and RANKS[there] >= RANKS[here] and RANKS[there] > 0:
                bad.append(f"{name} -> {t}")
    assert not bad, "imports pointing up or across the layers: " + ", ".join(sorted(bad))


def test_only_the_two_simulation_edges_import_sim_vehicle() -> None:
    bad = [f"{n} -> {t}" for n, ts in project_edges().items() if n.startswith("ude_offboard")
           for t in ts if t.startswith("sim_vehicle") and n not in SIM_IMPORTERS]
    assert not bad, bad
    for importer in SIM_IMPORTERS:
        assert any(t.startswith("sim_vehicle") for t in project_edges()[importer])


def test_sim_vehicle_imports_only_control_config_and_errors() -> None:
    bad = [f"{n} -> {t}" for n, ts in project_edges().items() if n.startswith("sim_vehicle")
           for t in ts if t.startswith("ude_offboard")
           and not any(t == a or t.startswith(a + ".") for a in SIM_MAY_IMPORT)]
    assert not bad, bad


@pytest.mark.parametrize("name", sorted(m for m in MODULES if m.startswith(
    "ude_offboard.control")))
def test_control_core_is_pure(name: str) -> None:
    bad = []
    for mod, line in imports_of(name, MODULES[name]):
        if (name, _owner(mod)) == EXCEPTION:
            continue
        top = mod.split(".")[0]
        if mod.startswith("<") or top in CONTROL_FORBIDDEN:
            bad.append(f"line {line}: {mod}")
        elif top == "ude_offboard" and RANKS.get(_layer(mod) or "", 9) > 1:
            bad.append(f"line {line}: {mod}")
        elif top == "sim_vehicle":
            bad.append(f"line {line}: {mod}")
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))
    bad += [f"line {n.lineno}: call {n.func.id}" for n in ast.walk(tree)
            if isinstance(n, ast.Call) and getattr(n.func, "id", None) in ("open", "exec", "eval")]
    assert not bad, f"{name} is not pure: {bad}"


def test_no_module_over_600_lines() -> None:
    long = {n: len(p.read_text(encoding="utf-8").splitlines()) for n, p in MODULES.items()}
    assert not {n: k for n, k in long.items() if k > 600}
