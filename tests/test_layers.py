"""The code's layers on disk (DESIGN.md section 8, docs/architecture.md), read from the source
with `ast`: the top level of `bullet_therapy/` is the pure core; each part of the shell is one
subpackage that imports only the core and lower-ranked parts; each outside library has one
home; no private name crosses a package; only `commands/` prints or exits. Every import
counts, at the top of a module or inside a function, and so does a dynamic one
(`importlib.import_module("x")`): a lazy import is still a dependency. Then, as mne's
`test_import_nesting.py` does, a fresh interpreter imports the layers and lists what they
loaded."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "bullet_therapy"

#: The shell's parts, lowest first: a part imports the core, its own modules and parts of a
#: lower rank only (sim and storage, both rank 1, know nothing of each other).
RANKS = {"sim": 1, "storage": 1, "devices": 2, "trials": 3, "study": 4, "analysis": 5, "gui": 6,
         "commands": 7}

#: Each outside library's one home (a package, or a module: the prefix of a dotted name).
LIBRARY_HOME = {
    "pybullet": "bullet_therapy.sim",
    "tkinter": "bullet_therapy.gui",
    "serial": "bullet_therapy.devices.inputs.serial",
    "sounddevice": "bullet_therapy.devices.audio.backend_sounddevice",
    "simpleaudio": "bullet_therapy.devices.audio.backend_simpleaudio",
    "matplotlib": "bullet_therapy.analysis.figures",
    "argparse": "bullet_therapy.commands",
}

#: What the core never imports, beyond the libraries above: no process, file-system or
#: terminal machinery (the core is numbers in, numbers out).
CORE_FORBIDDEN = set(LIBRARY_HOME) | {"subprocess", "multiprocessing", "socket", "fcntl", "tempfile",
                                      "shutil", "threading"}


def _module_name(path):
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(dotted):
    p = ROOT.joinpath(*dotted.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def _owner(dotted):
    """The longest prefix of ``dotted`` that is a module or package of the checkout."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        if _is_module(".".join(parts[:n])):
            return ".".join(parts[:n])
    return None


class _Reader(ast.NodeVisitor):
    def __init__(self, me, package):
        self.me, self.package = me, package
        self.external, self.internal, self.private = set(), set(), set()

    def _add(self, name):
        if name.split(".")[0] == "bullet_therapy":
            owner = _owner(name)
            if owner:
                self.internal.add(owner)
        else:
            self.external.add(name.split(".")[0])

    def visit_Import(self, node):
        for a in node.names:
            self._add(a.name)

    def visit_ImportFrom(self, node):
        if node.level:
            base = self.package.split(".")
            base = base[: len(base) - (node.level - 1)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        if mod.split(".")[0] != "bullet_therapy":
            self._add(mod)
            return
        for a in node.names:        # `from . import gui` names a module
            full = f"{mod}.{a.name}"
            if _is_module(full):
                self._add(full)
            else:
                self._add(mod)
                if a.name.startswith("_") and not a.name.startswith("__"):
                    self.private.add((_owner(mod), a.name))

    def visit_Call(self, node):
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
        # importlib.import_module("x"), __import__("x"), find_spec("x"), a helper _import("x")
        if ((name and "import" in name.lower()) or name == "find_spec") and (node.args
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            self._add(node.args[0].value)
        self.generic_visit(node)


def _read(path):
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    r = _Reader(me, package)
    r.visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return me, r


GRAPH = {}
for _f in sorted(PKG.rglob("*.py")):
    _me, _r = _read(_f)
    GRAPH[_me] = _r


def part(module):
    """``None`` for the core (a top-level module or the package itself), else the shell part."""
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and (PKG / parts[1]).is_dir()) else None


CORE = sorted(m for m in GRAPH if part(m) is None and m != "bullet_therapy")


def test_the_graph_is_read():
    assert "bullet_therapy.shoulder" in CORE and "bullet_therapy.trials.loop" in GRAPH
    assert "bullet_therapy.sim.world" in GRAPH["bullet_therapy.trials.trial"].internal
    assert "pybullet" in GRAPH["bullet_therapy.sim.connection"].external
    assert "tkinter" in GRAPH["bullet_therapy.gui.operator_window"].external


def test_every_shell_folder_has_a_rank():
    folders = {p.name for p in PKG.iterdir() if (p / "__init__.py").exists()} - {"assets"}
    assert folders == set(RANKS), f"folders without a rank (or ranks without a folder): {folders ^ set(RANKS)}"


def test_no_import_cycle():
    graph = {m: r.internal - {"bullet_therapy"} for m, r in GRAPH.items()}
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if d.startswith(m + "."):   # a package's __init__ importing its own modules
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
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_each_module_imports_only_the_core_and_lower_parts(module):
    mine = part(module)
    wrong = []
    for d in sorted(GRAPH[module].internal):
        theirs = part(d)
        if d == "bullet_therapy" or theirs is None or theirs == mine:
            if mine is None and theirs is not None:
                wrong.append(d)
            continue
        if mine is None or RANKS[theirs] >= RANKS[mine]:
            wrong.append(d)
    assert not wrong, (f"{module} ({mine or 'core'}, rank {RANKS.get(mine, 0)}) imports "
                       + ", ".join(f"{d} ({part(d)}, rank {RANKS[part(d)]})" for d in wrong))


@pytest.mark.parametrize("module", CORE)
def test_the_core_is_pure(module):
    bad = GRAPH[module].external & CORE_FORBIDDEN
    assert not bad, f"the core module {module} imports {sorted(bad)}"


@pytest.mark.parametrize("library", sorted(LIBRARY_HOME))
def test_each_outside_library_has_one_home(library):
    home = LIBRARY_HOME[library]
    users = sorted(m for m, r in GRAPH.items() if library in r.external)
    strays = [m for m in users if not (m == home or m.startswith(home + "."))]
    assert not strays, f"{library} belongs in {home} only; also imported by {strays}"
    if library not in ("simpleaudio", "sounddevice"):     # optional extras: maybe absent
        assert users, f"nothing imports {library}: is LIBRARY_HOME out of date?"


def test_no_private_name_crosses_a_package():
    def pkg(m):
        return m if (ROOT.joinpath(*m.split(".")) / "__init__.py").exists() else m.rsplit(".", 1)[0]

    crossings = [f"{m} takes {name} from {owner}" for m, r in GRAPH.items() for owner, name in r.private
                 if owner and pkg(owner) != pkg(m)]
    assert not crossings, "; ".join(sorted(crossings))


#: Output outside commands/, with the reason it is not a summary or an exit status.
OUTPUT_ALLOWED = {
    "bullet_therapy.sim.display_probe": "the probe's child process reports to its parent on stdout",
    "bullet_therapy.sim.connection": "keeps PyBullet's C output off stdout (flushes, and with a window "
                                     "rebinds sys.stdout to a copy of the real one); it writes nothing",
}


def _output_calls(tree):
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print":
            found.append((node.lineno, "print"))
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "sys"
              and node.attr in ("exit", "stdout", "stderr")):
            found.append((node.lineno, f"sys.{node.attr}"))
    return found


@pytest.mark.parametrize("module", sorted(m for m in GRAPH if part(m) != "commands"))
def test_only_the_commands_print_or_exit(module):
    if module in OUTPUT_ALLOWED:
        return
    path = ROOT.joinpath(*module.split("."))
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    found = _output_calls(ast.parse(path.read_text(encoding="utf-8")))
    assert not found, (f"{module} writes to the terminal or exits (lines "
                       + ", ".join(f"{n}: {what}" for n, what in found)
                       + "): return a value or raise, and let bullet_therapy/commands/ say it")


def test_tools_live_outside_the_installed_package():
    assert not [p.name for p in PKG.rglob("*.py") if p.stem.startswith("fuzz") or p.stem == "xserver"]
    assert (ROOT / "tools" / "fuzz.py").exists() and (ROOT / "tools" / "xserver.py").exists()
    assert not [m for m, r in GRAPH.items() if "tools" in r.external], "the package imports tools/"
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    packages = {_module_name(p.parent) for p in PKG.rglob("__init__.py")}
    assets = {p for p in listed if p.startswith("bullet_therapy.assets")}
    assert listed - assets == packages, f"pyproject.toml's packages differ from the folders: {listed ^ packages}"


def _loaded_by(modules):
    code = ("import importlib, json, sys\n"
            f"for m in {modules!r}: importlib.import_module(m)\n"
            "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules})))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(ROOT), timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return set(json.loads(r.stdout.strip().splitlines()[-1]))


def test_importing_the_core_loads_no_shell_library():
    loaded = _loaded_by(CORE)
    assert not loaded & set(LIBRARY_HOME), sorted(loaded & set(LIBRARY_HOME))


def test_importing_trials_study_and_analysis_loads_no_tkinter():
    modules = sorted(m for m in GRAPH if part(m) in ("trials", "study", "analysis"))
    loaded = _loaded_by(modules)
    assert "tkinter" not in loaded and "_tkinter" not in loaded
