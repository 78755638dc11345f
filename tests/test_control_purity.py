"""The control core imports no I/O: sockets, clocks, files, threads, MAVLink or MCAP."""

import ast
from pathlib import Path

CONTROL = Path(__file__).resolve().parents[1] / "ude_offboard" / "control"
FORBIDDEN = {"socket", "time", "os", "pathlib", "io", "pymavlink", "mcap", "threading",
             "asyncio", "subprocess", "select", "selectors", "shutil", "tempfile",
             "multiprocessing", "datetime", "logging", "tomllib", "builtins"}
# ude_offboard.control may re-export load_params from ude_offboard.config: the one allowed edge.
ALLOWED_EDGES = {("__init__.py", "ude_offboard.config")}


def imported(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) in (
                "__import__", "open", "exec", "eval"):
            yield f"<call {node.func.id}>"


def test_control_core_is_pure():
    files = sorted(CONTROL.glob("*.py"))
    assert len(files) >= 8
    bad = []
    for f in files:
        for mod in imported(ast.parse(f.read_text(), filename=str(f))):
            if (f.name, mod) in ALLOWED_EDGES:
                continue
            top = mod.split(".")[0]
            if mod.startswith("<call") or top in FORBIDDEN:
                bad.append(f"{f.name}: {mod}")
            elif top == "ude_offboard" and not (mod.startswith("ude_offboard.control")
                                                or mod == "ude_offboard.errors"):
                bad.append(f"{f.name}: {mod}")
    assert not bad, "impure imports in ude_offboard/control: " + ", ".join(bad)
