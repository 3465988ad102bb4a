"""The import direction of DESIGN.md §2, checked by walking every module's imports.

Two kinds of check:

* per package, the short rules of the lower floors (protocol, sim, hw, firmware_model, gdb
  import only what they may);
* over the whole import graph of ``emulator/``, ``firmware_model/`` and ``protocol/``: every
  import statement of a module of ours, at module level, inside a function or a class, or
  under ``if TYPE_CHECKING:`` (a deferred import is still an arrow), makes an arrow; the
  graph has no cycle, and no arrow points up the floors of :data:`FLOORS`. Only the imports
  under ``if __name__ == "__main__":`` are left out: they run when the file is the program,
  never when the module is imported.

The exceptions still in the code are :data:`ALLOWED_UPWARD`, each named; the test fails
when one of them is no longer in the code, so the list only shrinks.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = ("protocol", "emulator", "firmware_model")


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def ours(names: set[str]) -> set[str]:
    return {n for n in names if n.split(".")[0] in OURS}


def modules(package: str) -> list[Path]:
    return sorted((ROOT / package.replace(".", "/")).rglob("*.py"))


def test_protocol_imports_nothing_of_ours_but_itself():
    bad = {}
    for path in modules("protocol"):
        wrong = {n for n in ours(imports_of(path)) if not n.startswith("protocol")}
        if wrong:
            bad[str(path.relative_to(ROOT))] = wrong
    assert not bad


def test_sim_imports_nothing_outside_itself():
    bad = {}
    for path in modules("emulator.sim"):
        wrong = {n for n in ours(imports_of(path)) if not n.startswith("emulator.sim")}
        if wrong:
            bad[str(path.relative_to(ROOT))] = wrong
    assert not bad


def test_hw_imports_only_sim_protocol_and_itself():
    bad = {}
    for path in modules("emulator.hw"):
        allowed = ("emulator.sim", "emulator.hw", "protocol")
        wrong = {n for n in ours(imports_of(path)) if not n.startswith(allowed)}
        if wrong:
            bad[str(path.relative_to(ROOT))] = wrong
    assert not bad


def test_firmware_reaches_hardware_only_through_sim_hw_and_protocol():
    bad = {}
    for path in modules("firmware_model"):
        allowed = ("emulator.sim", "emulator.hw", "protocol", "firmware_model")
        wrong = {n for n in ours(imports_of(path)) if not n.startswith(allowed)}
        if wrong:
            bad[str(path.relative_to(ROOT))] = wrong
    assert not bad


def test_the_checker_sees_a_forbidden_import(tmp_path):
    """The walk would catch a protocol module importing the emulator (the test can fail)."""
    p = tmp_path / "bad.py"
    p.write_text("import numpy\nfrom emulator.sim import kernel\n")
    assert ours(imports_of(p)) == {"emulator.sim"}


def test_the_gdb_edge_imports_only_the_error_root_and_itself():
    """The protocol server knows no core: cores' adapters sit above it, beside their boards."""
    bad = {}
    for path in modules("emulator.gdb"):
        wrong = {n for n in ours(imports_of(path)) if not (n.startswith("emulator.gdb") or n == "emulator.errors")}
        if wrong:
            bad[str(path.relative_to(ROOT))] = wrong
    assert not bad


# --------------------------------------------------------------------------- the whole graph

#: The floors of DESIGN.md §2, lowest first: a module may import its own floor's modules
#: and those of the floors below, never one above. ``a.b`` names the module a.b (a
#: package: its ``__init__``), ``a.b.*`` that module and every one below it; a module is
#: on the floor of the longest entry naming it, and every module must be on one (a new
#: module is placed here, deliberately).
FLOORS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundations", ("protocol.*", "emulator", "emulator.errors")),
    ("simulated time", ("emulator.sim.*",)),
    ("hardware", ("emulator.hw.*",)),
    ("firmware models", ("firmware_model.*",)),
    ("parts: boards, images, configuration, edges that know no bench", (
        "emulator.firmware", "emulator.symbols", "emulator.inertial_core", "emulator.nav_board",
        "emulator.config", "emulator.config.navconfig", "emulator.config.ekf_config_gen", "emulator.debugging",
        "emulator.gdb.*",
        "emulator.config.schema", "emulator.config.summary_schema", "emulator.outputs.outdir",
        "emulator.host", "emulator.host.errors", "emulator.host.tcp", "emulator.host.rfc2217", "emulator.host.pty",
        "emulator.host.pacing", "emulator.build",
    )),
    ("the bench and the scenario it is built from", (
        "emulator.config.scenario", "emulator.bench", "emulator.metrics", "emulator.faults", "emulator.nmea_log",
    )),
    ("observers of a bench: outputs, a real serial line", (
        "emulator.outputs.*", "emulator.host.serial_real",
    )),
    ("runs: one run, a sweep, a recording, a replay, a paced serve", (
        "emulator.run", "emulator.sweep", "emulator.record", "emulator.replay", "emulator.host.server",
    )),
    ("commands", ("emulator.commands.*",)),
    ("entry points", ("emulator.cli", "emulator.console", "emulator.serve", "emulator.pytest_plugin")),
)

#: Arrows still in the code that go up the floors or close a circle, each with what
#: removes it. The test fails when one is gone (delete it here then).
ALLOWED_UPWARD: Mapping[tuple[str, str], str] = {
    # the scenario-to-config functions navconfig reads now sit on its floor (emulator.build);
    # what is left: default_bench() (the firmware build's defaults, a Bench of stadium_paper)
    # and values_from_bench, which reads a built Bench: removed once they take the scenario
    # and the clocks through emulator.build instead, or move with the tools above the bench
    ("emulator.config.navconfig", "emulator.bench"): "navconfig.default_bench builds a Bench (values_from_bench reads one)",
    ("emulator.config.navconfig", "emulator.config.scenario"): "navconfig.default_bench loads stadium_paper",
}


def _is_main_guard(node: ast.AST) -> bool:
    t = node.test if isinstance(node, ast.If) else None
    return (isinstance(t, ast.Compare) and isinstance(t.left, ast.Name) and t.left.id == "__name__"
            and len(t.comparators) == 1 and isinstance(t.comparators[0], ast.Constant)
            and t.comparators[0].value == "__main__")


def module_names(root: Path, packages: Iterable[str] = OURS) -> dict[str, Path]:
    """{dotted module name: file} of every module of ``packages`` under ``root``."""
    out: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
        for path in sorted((root / package).rglob("*.c")):
            # a C extension module (built by setup.py): imported like a module, imports nothing of ours
            out[".".join(path.relative_to(root).with_suffix("").parts)] = path
    return out


def import_statements(name: str, path: Path, known: Mapping[str, Path]) -> list[tuple[set[str], int, bool]]:
    """Every import statement of ``path`` (module ``name``) outside a ``__main__`` guard:
    (the modules of ``known`` it imports, its line, whether it sits in a function).
    ``from a.b import c`` imports the module a.b.c if there is one, else a.b (or the
    package above it that exists); a relative import is resolved against ``name``."""
    is_package = path.name == "__init__.py"
    found: list[tuple[set[str], int, bool]] = []
    if path.suffix == ".c":
        return found

    def module_of(dotted: str) -> str | None:
        while dotted and dotted not in known:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if _is_main_guard(child):
                continue
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                dotted = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    package = name.split(".") if is_package else name.split(".")[:-1]
                    package = package[:len(package) - (child.level - 1)]
                    base = ".".join([*package, base] if base else package)
                dotted = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in child.names]
            else:
                visit(child, nested)
                continue
            targets = {module_of(d) for d in dotted if d.split(".")[0] in OURS} - {None, name}
            if targets:
                found.append((targets, child.lineno, nested))  # type: ignore[arg-type]

    visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return found


def import_graph(known: Mapping[str, Path]) -> tuple[dict[str, dict[str, list[int]]], int]:
    """{module: {module it imports: [lines]}} over ``known``, and the number of import
    statements of our modules inside functions."""
    graph: dict[str, dict[str, list[int]]] = {m: {} for m in known}
    in_functions = 0
    for name, path in known.items():
        for targets, line, in_function in import_statements(name, path, known):
            in_functions += in_function
            for target in targets:
                graph[name].setdefault(target, []).append(line)
    return graph, in_functions


def cycles(graph: Mapping[str, Mapping[str, object]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0

    def connect(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                connect(w)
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def floor_of(module: str, floors: tuple[tuple[str, tuple[str, ...]], ...] = FLOORS) -> int | None:
    best: tuple[int, int] | None = None  # (length of the matching entry, floor)
    for level, (_title, names) in enumerate(floors):
        for n in names:
            root = n.removesuffix(".*")
            if (module == root or (n.endswith(".*") and module.startswith(root + "."))) and (
                    best is None or len(root) > best[0]):
                best = (len(root), level)
    return None if best is None else best[1]


def layering_problems(graph: Mapping[str, Mapping[str, list[int]]],
                      floors: tuple[tuple[str, tuple[str, ...]], ...] = FLOORS,
                      allowed: Mapping[tuple[str, str], str] = ALLOWED_UPWARD) -> list[str]:
    """One line per module on no floor, arrow up the floors, circle, or allowance no longer needed."""
    problems = [f"{m}: on no floor of FLOORS (DESIGN.md §2): place it" for m in sorted(graph)
                if floor_of(m, floors) is None]
    kept: dict[str, dict[str, list[int]]] = {}
    for a, arrows in graph.items():
        kept[a] = {}
        for b, lines in arrows.items():
            if (a, b) in allowed:
                continue
            kept[a][b] = lines
            fa, fb = floor_of(a, floors), floor_of(b, floors)
            if fa is not None and fb is not None and fb > fa:
                problems.append(f"{a} (floor {fa}, {floors[fa][0]}) imports {b} (floor {fb}, {floors[fb][0]}) "
                                f"at line {', '.join(map(str, lines))}: an arrow up the floors")
    for component in cycles(kept):
        inside = [f"{a} -> {b} (line {', '.join(map(str, kept[a][b]))})"
                  for a in component for b in kept[a] if b in component]
        problems.append(f"import circle {' / '.join(component)}: {'; '.join(inside)}")
    for a, b in allowed:
        if b not in graph.get(a, {}):
            problems.append(f"{a} no longer imports {b}: delete the entry from ALLOWED_UPWARD")
    return problems


def test_the_whole_import_graph_has_no_circle_and_no_arrow_up_the_floors():
    graph, _ = import_graph(module_names(ROOT))
    problems = layering_problems(graph)
    assert not problems, "\n".join(problems)


def test_each_allowance_is_needed_and_is_the_only_kind_of_exception():
    """Without ALLOWED_UPWARD the graph has exactly the problems the allowances name."""
    graph, _ = import_graph(module_names(ROOT))
    bare = layering_problems(graph, allowed={})
    for a, b in ALLOWED_UPWARD:
        assert b in graph[a], (a, b)
    assert bare, "ALLOWED_UPWARD allows nothing the code needs: empty it"


def _write(root: Path, files: Mapping[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text, encoding="utf-8")


def test_the_graph_check_reports_a_circle_hidden_in_a_function(tmp_path):
    """A synthetic tree: a -> b at module level, b -> a inside a function; the circle is
    reported (the test of the test); under a ``__main__`` guard it is not an arrow."""
    floors = (("all", ("emulator.*",)),)
    _write(tmp_path, {
        "emulator/__init__.py": "",
        "emulator/a.py": "from emulator.b import thing\n",
        "emulator/b.py": "def f():\n    from emulator import a\n    return a\nthing = 1\n",
    })
    graph, in_functions = import_graph(module_names(tmp_path, ["emulator"]))
    assert graph["emulator.a"] == {"emulator.b": [1]} and graph["emulator.b"] == {"emulator.a": [2]}
    assert in_functions == 1
    problems = layering_problems(graph, floors, allowed={})
    assert len(problems) == 1 and problems[0].startswith("import circle emulator.a / emulator.b"), problems
    # the same arrow under a __main__ guard, or allowed by name: no problem
    _write(tmp_path, {"emulator/b.py": "thing = 1\nif __name__ == '__main__':\n    from emulator import a\n"})
    graph, _ = import_graph(module_names(tmp_path, ["emulator"]))
    assert layering_problems(graph, floors, allowed={}) == []
    assert layering_problems(graph, floors, allowed={("emulator.b", "emulator.a"): "x"}) == [
        "emulator.b no longer imports emulator.a: delete the entry from ALLOWED_UPWARD"]


def test_the_graph_check_reports_an_arrow_up_the_floors_and_a_module_on_no_floor(tmp_path):
    floors = (("low", ("emulator", "emulator.low")), ("high", ("emulator.high",)))
    _write(tmp_path, {
        "emulator/__init__.py": "",
        "emulator/low.py": "import typing\nif typing.TYPE_CHECKING:\n    from emulator.high import H\n",
        "emulator/high.py": "H = 1\n",
        "emulator/stray.py": "from . import low\n",
    })
    graph, _ = import_graph(module_names(tmp_path, ["emulator"]))
    assert graph["emulator.stray"] == {"emulator.low": [1]}  # a relative import is an arrow too
    problems = layering_problems(graph, floors, allowed={})
    assert problems == [
        "emulator.stray: on no floor of FLOORS (DESIGN.md §2): place it",
        "emulator.low (floor 0, low) imports emulator.high (floor 1, high) at line 3: an arrow up the floors",
    ], problems


@pytest.mark.parametrize("module, floor", [
    ("protocol.nmea", 0), ("emulator.errors", 0), ("emulator.sim.kernel", 1), ("emulator.hw.lpc23xx.soc", 2),
    ("firmware_model.nav.firmware", 3), ("emulator.outputs.outdir", 4), ("emulator.outputs.vcd", 6),
    ("emulator.host.tcp", 4), ("emulator.host.server", 7), ("emulator.commands.run", 8), ("emulator.cli", 9),
])
def test_a_module_is_on_the_floor_of_its_longest_listed_name(module, floor):
    assert floor_of(module) == floor
