"""One error tree per package (issue 18, item 6), checked over every module of the three
packages: every exception class defined belongs to its package's tree and is drawn in an
``errors`` module's docstring, and no builtin exception is raised bare.

The trees and their roots (the longest package prefix wins):

* ``emulator``: :class:`emulator.errors.EmulatorError`
* ``emulator.sim``: :class:`emulator.sim.errors.SimError` (the kernel's floor, below the rest)
* ``emulator.hw`` and its subpackages: :class:`emulator.hw.errors.HardwareError`
* ``firmware_model``: :class:`firmware_model.errors.FirmwareModelError`
* ``protocol``: :class:`protocol.errors.ProtocolError`

The checks are functions of a package's folder and name, so they are also run against a
synthetic package that breaks each rule once: they can fail.
"""

from __future__ import annotations

import ast
import builtins
import importlib
import inspect
import pkgutil
import sys
import textwrap
from pathlib import Path

import pytest

from emulator.errors import EmulatorError, RunFailed
from emulator.hw.errors import HardwareError
from emulator.sim.errors import SimError
from firmware_model.errors import FirmwareModelError
from protocol.errors import ProtocolError

ROOT = Path(__file__).resolve().parent.parent

ROOTS: dict[str, type[BaseException]] = {
    "emulator": EmulatorError,
    "emulator.sim": SimError,
    "emulator.hw": HardwareError,
    "firmware_model": FirmwareModelError,
    "protocol": ProtocolError,
}

#: builtins that may be raised bare: they are not errors a caller handles but the language's
#: protocols (an abstract method, an invariant that cannot fail, leaving a script)
RAISE_ALLOWED = frozenset({"NotImplementedError", "AssertionError", "SystemExit"})

BUILTIN_EXCEPTIONS = frozenset(
    name for name, obj in vars(builtins).items() if isinstance(obj, type) and issubclass(obj, BaseException)
)


def module_names(package: str, folder: Path) -> list[str]:
    """``package`` and every module under it (by walking ``folder``, not the installed copy)."""
    names = [package]
    names += [m.name for m in pkgutil.walk_packages([str(folder)], package + ".")]
    return sorted(names)


def root_of(module: str, roots: dict[str, type[BaseException]]) -> type[BaseException]:
    best = max((p for p in roots if module == p or module.startswith(p + ".")), key=len)
    return roots[best]


def exception_classes(module: str) -> list[type[BaseException]]:
    """The exception classes ``module`` defines at its top level (not those it imports)."""
    mod = importlib.import_module(module)
    return [obj for obj in vars(mod).values()
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == module]


def classes_outside_their_tree(package: str, folder: Path, roots: dict[str, type[BaseException]]) -> list[str]:
    """``module.Class`` for every exception class not under its package's root. A class that
    is a ``BaseException`` but no ``Exception`` (a signal, as ``KeyboardInterrupt``: one that
    ``except Exception`` must not stop) is not an error and is left out."""
    bad = []
    for module in module_names(package, folder):
        root = root_of(module, roots)
        for cls in exception_classes(module):
            if issubclass(cls, Exception) and not issubclass(cls, root):
                bad.append(f"{module}.{cls.__name__} (not a {root.__name__})")
    return bad


def classes_not_drawn(package: str, folder: Path) -> list[str]:
    """``module.Class`` for every exception class (an ``Exception``) that no ``errors``
    module's docstring of its package or a package above it names."""
    modules = module_names(package, folder)
    docs = {m: importlib.import_module(m).__doc__ or "" for m in modules if m.rsplit(".", 1)[-1] == "errors"}
    bad = []
    for module in modules:
        parts = module.split(".")
        above = [".".join(parts[:i]) + ".errors" for i in range(1, len(parts) + 1)]
        text = "\n".join(docs.get(m, "") for m in above)
        for cls in exception_classes(module):
            if issubclass(cls, Exception) and cls.__name__ not in text:
                bad.append(f"{module}.{cls.__name__}")
    return bad


def bare_builtin_raises(folder: Path, allowed: frozenset[str] = RAISE_ALLOWED) -> list[str]:
    """``file:line: raise Name`` for every ``raise`` of a builtin exception (called or not)."""
    bad = []
    for path in sorted(folder.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Raise) or node.exc is None:
                continue
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name) and exc.id in BUILTIN_EXCEPTIONS and exc.id not in allowed:
                bad.append(f"{path.relative_to(folder.parent)}:{node.lineno}: raise {exc.id}")
    return bad


# --------------------------------------------------------------------------- the project


@pytest.mark.parametrize("package", ["emulator", "firmware_model", "protocol"])
def test_every_exception_class_is_in_its_packages_tree(package: str) -> None:
    assert classes_outside_their_tree(package, ROOT / package, ROOTS) == []


@pytest.mark.parametrize("package", ["emulator", "firmware_model", "protocol"])
def test_every_exception_class_is_drawn_in_an_errors_docstring(package: str) -> None:
    assert classes_not_drawn(package, ROOT / package) == []


@pytest.mark.parametrize("package", ["emulator", "firmware_model", "protocol"])
def test_no_builtin_exception_is_raised_bare(package: str) -> None:
    assert bare_builtin_raises(ROOT / package) == []


def test_the_walk_sees_every_module() -> None:
    # a walk that silently missed a subpackage would check nothing there
    names = module_names("emulator", ROOT / "emulator")
    for expected in ("emulator.hw.arm7.core", "emulator.hw.mcs51.errors", "emulator.host.server",
                     "emulator.gdb.session", "emulator.outputs.outdir", "emulator.sim.clock"):
        assert expected in names
    # every .py file, and each compiled extension module that is built (its .so beside it)
    built = {p.name.split(".")[0] + str(p.parent) for p in (ROOT / "emulator").rglob("*.so")}
    assert len(names) == len(list((ROOT / "emulator").rglob("*.py"))) + len(built)


def test_each_root_is_the_only_root_of_its_tree() -> None:
    # the roots derive from Exception alone: none is a branch of another tree
    for root in ROOTS.values():
        assert root.__bases__ == (Exception,), root


def test_what_were_bare_builtins_still_catch_as_the_builtin() -> None:
    # existing ``except ValueError`` keeps working: a sample of the former bare raises
    from emulator.hw.serial_port import Uart16550
    from emulator.sim.rng import RandomStreams
    from protocol.inertial import FRAME_LENGTH  # noqa: F401 - protocol imports cleanly

    with pytest.raises(ValueError, match="Not a valid seed"):
        RandomStreams(-1)
    streams = RandomStreams(1)
    streams.stream("a")
    with pytest.raises(SimError, match="already issued"):
        streams.stream("a")
    with pytest.raises(HardwareError) as info:
        Uart16550(None, None, None, trigger_level=3, name="u")  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError)


def test_run_failed_carries_its_facts_through_a_pickle() -> None:
    import pickle

    failed = RunFailed(ValueError("boom"), stopped_at_s=1.5, out_dir=Path("/x"), board="nav", where="f (a.c:3)",
                       description="nav firmware: boom")
    again = pickle.loads(pickle.dumps(failed))
    assert type(again) is RunFailed and str(again) == "nav firmware: boom"
    assert (again.stopped_at_s, again.out_dir, again.board, again.where) == (1.5, Path("/x"), "nav", "f (a.c:3)")
    assert isinstance(again.cause, ValueError) and str(again.cause) == "boom"
    assert str(RunFailed(KeyError("k"), stopped_at_s=0.0)) == "'k'"  # the cause's message by default


# --------------------------------------------------------------------------- the checks can fail


SYNTHETIC = {
    "__init__.py": "",
    "errors.py": '''
        """The tree::

            FakeError(Exception)
            └── DrawnError(FakeError, ValueError)
        """


        class FakeError(Exception):
            pass


        class DrawnError(FakeError, ValueError):
            pass
    ''',
    "mod.py": '''
        from fakepkg.errors import FakeError


        class Rogue(ValueError):
            """outside the tree, and drawn nowhere"""


        class Undrawn(FakeError):
            """in the tree, not in the drawing"""


        class Signal(BaseException):
            """not an error: left out"""


        def f(x):
            if x:
                raise ValueError("bare")
            if x is None:
                raise RuntimeError
            raise NotImplementedError
    ''',
    "sub/__init__.py": "",
    "sub/deep.py": '''
        def g():
            raise TypeError("deep")
    ''',
}


@pytest.fixture
def fakepkg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "fakepkg"
    for name, text in SYNTHETIC.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(textwrap.dedent(text).lstrip(), encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield folder
    for name in [m for m in sys.modules if m == "fakepkg" or m.startswith("fakepkg.")]:
        del sys.modules[name]


def test_the_checks_fail_on_a_package_that_breaks_each_rule(fakepkg: Path) -> None:
    from fakepkg.errors import FakeError

    assert classes_outside_their_tree("fakepkg", fakepkg, {"fakepkg": FakeError}) == [
        "fakepkg.mod.Rogue (not a FakeError)"]
    assert classes_not_drawn("fakepkg", fakepkg) == ["fakepkg.mod.Rogue", "fakepkg.mod.Undrawn"]
    assert bare_builtin_raises(fakepkg) == [
        "fakepkg/mod.py:18: raise ValueError",
        "fakepkg/mod.py:20: raise RuntimeError",
        "fakepkg/sub/deep.py:2: raise TypeError",
    ]
