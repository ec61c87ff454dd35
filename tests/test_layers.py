"""The code's layers (DESIGN.md section 8), read from the source with `ast`: no import cycle,
nothing imports the command line, the pure core imports no device, window or parser, pybullet
only in the simulation modules, tkinter only in bullet_therapy/gui/. Every import counts, at
the top of a module or inside a function (a lazy import is still a dependency)."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "bullet_therapy"

#: The pure core: science only (numpy, the standard library's pure parts).
CORE = {"shoulder", "discomfort_map", "tasks", "metrics", "beeps", "participant", "safety",
        "iiwa", "impedance", "reachability", "session", "cohort_replay", "compensation", "errors",
        "naming", "patient", "gh_calibration", "recovery", "json_input"}
#: What the core must never import.
FORBIDDEN_IN_CORE = {"pybullet", "tkinter", "serial", "sounddevice", "simpleaudio", "matplotlib",
                     "argparse"}
#: The simulation modules: the only importers of pybullet.
SIMULATION = {"world", "reachability"}
#: The top of the program: nothing imports these (the fuzzer runs the CLI in subprocesses).
ENTRY_POINTS = {"cli", "fuzz"}


def _module_name(path):
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path):
    """(module, imported top-level names, intra-package modules) of one file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    external, internal = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                name = a.name
                (internal if name.split(".")[0] == "bullet_therapy" else external).add(
                    name if name.startswith("bullet_therapy") else name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] == "bullet_therapy":
                for a in node.names:      # `from . import gui` names a module
                    internal.add(f"{mod}.{a.name}" if _is_module(f"{mod}.{a.name}") else mod)
            else:
                external.add(mod.split(".")[0])
    return me, external, {m for m in internal if m != me}


def _is_module(dotted):
    p = PKG.parent.joinpath(*dotted.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def _graph():
    files = sorted(PKG.rglob("*.py"))
    mods = {}
    for f in files:
        me, ext, internal = _imports(f)
        mods[me] = (ext, {m for m in internal if _is_module(m)})
    return mods


GRAPH = _graph()


def _short(m):
    return m.split(".", 1)[1] if "." in m else m


def test_the_graph_is_read():
    assert "bullet_therapy.session" in GRAPH and "bullet_therapy.gui.operator_window" in GRAPH
    assert "bullet_therapy.trial" in GRAPH["bullet_therapy.app"][1]


def test_no_import_cycle():
    graph = {m: deps - {"bullet_therapy"} for m, (_, deps) in GRAPH.items()}
    # a package's __init__ importing its own modules is not a cycle through them
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if d.startswith(m + "."):
                continue
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(_short(x) for x in c) for c in cycles)


def test_nothing_imports_the_entry_points():
    for m, (_, deps) in GRAPH.items():
        for entry in ENTRY_POINTS:
            target = f"bullet_therapy.{entry}"
            if m != target:
                assert target not in deps, f"{_short(m)} imports {entry}"


@pytest.mark.parametrize("module", sorted(CORE))
def test_the_core_imports_no_device_window_or_parser(module):
    ext, deps = GRAPH[f"bullet_therapy.{module}"]
    assert not (ext & FORBIDDEN_IN_CORE), f"{module} imports {sorted(ext & FORBIDDEN_IN_CORE)}"
    # the package itself (its __version__) is no shell
    shell = {d for d in deps if d != "bullet_therapy" and _short(d).split(".")[0] not in CORE}
    assert not shell, f"the core module {module} imports the shell: {sorted(_short(d) for d in shell)}"


def test_pybullet_only_in_the_simulation_and_tkinter_only_in_the_gui():
    for m, (ext, _) in GRAPH.items():
        if "pybullet" in ext:
            assert _short(m) in SIMULATION, f"{_short(m)} imports pybullet"
        if "tkinter" in ext:
            assert m.startswith("bullet_therapy.gui"), f"{_short(m)} imports tkinter"
