"""The public API's docstrings (``hover_twin.__all__``) have the sections the API reference shows.

Google style (mkdocs.yml: ``docstring_style: google``; ``docs/api.md`` renders them):

- a function or method with parameters has ``Args:`` naming each of them; one that returns a value
  has ``Returns:`` (a generator: ``Yields:``); one that raises an exception class of the package
  in its own body has ``Raises:`` naming it, and every name under ``Raises:`` is an exception;
- a class documents its constructor: ``Attributes:`` naming every field of a dataclass, member of
  an enum or field of a named tuple, else ``Args:`` naming its ``__init__``'s parameters; its
  public methods and properties have docstrings (the methods by the rules above);
- a module has a docstring; the modules ``metrics`` and ``hil`` are checked member by member
  (the names they define or list in ``__all__``), ``identify`` and ``compare`` by their docstring
  and their main functions (``identify_plant``, ``compare_log``);
- the exceptions a call raises through the functions it calls are pinned by :data:`PROVOKED`: each
  call raises it, and its docstring names it under ``Raises:``.

The parameter tables of ``hover_twin.params`` and ``hover_twin.controllers`` are left out here:
their docstrings come with their move into each controller's module.
"""

from __future__ import annotations

import ast
import builtins
import dataclasses
import enum
import importlib
import inspect
import re
import textwrap
import types

import numpy as np
import pytest

import hover_twin
from hover_twin.config import ConfigError

LEFT_OUT: tuple[str, ...] = ()  # every module of a public name is checked
MEMBERS_CHECKED = ("metrics", "hil")  # modules of __all__ whose members are checked one by one
SECTION = re.compile(r"^(\s*)(Args|Arguments|Parameters|Returns|Yields|Raises|Attributes|Examples?|Notes?|Warnings?):\s*$")
# griffe reads "name (type): text" at the start of a Returns section as the value's name and type
NAMED_VALUE = re.compile(r"^(\w+)?\s*(\(.+\))?:")
ENTRY = re.compile(r"^(\*{0,2}[A-Za-z_][\w.]*)\s*(\([^)]*\))?\s*:")


def sections(doc: str | None) -> dict[str, list[str]]:
    """Section name -> the names its entries start with (the first word before a colon)."""
    out: dict[str, list[str]] = {}
    lines = textwrap.dedent(doc or "").splitlines()
    if lines:  # the summary line is not indented like the rest
        lines = [lines[0].strip(), *textwrap.dedent("\n".join(lines[1:])).splitlines()]
    i = 0
    while i < len(lines):
        m = SECTION.match(lines[i])
        if not m:
            i += 1
            continue
        indent, name = len(m.group(1)), {"Arguments": "Args", "Parameters": "Args"}.get(m.group(2), m.group(2))
        entries: list[str] = []
        body_indent = None
        i += 1
        while i < len(lines) and (not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > indent):
            line = lines[i]
            if line.strip():
                level = len(line) - len(line.lstrip())
                body_indent = level if body_indent is None else body_indent
                if level == body_indent:
                    e = ENTRY.match(line.strip())
                    entries.append(e.group(1).lstrip("*") if e else line.strip())
            i += 1
        out[name] = entries
    return out


def first_line(doc: str | None, section: str) -> str | None:
    """The first line of a section's text."""
    lines = [line.strip() for line in (doc or "").splitlines()]
    if f"{section}:" in lines:
        i = lines.index(f"{section}:") + 1
        return lines[i] if i < len(lines) else ""
    return None


def _function_node(func) -> ast.FunctionDef:
    tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    return next(n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))


def _own_nodes(node: ast.AST):
    """The nodes of a function's own body (nested functions and classes left out)."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        yield child
        yield from _own_nodes(child)


def package_exception(value) -> bool:
    return isinstance(value, type) and issubclass(value, BaseException) and value.__module__.startswith("hover_twin")


def raised_package_errors(func) -> set[str]:
    """The package's exception classes ``func``'s own body raises by name."""
    names = set()
    for n in _own_nodes(_function_node(func)):
        if isinstance(n, ast.Raise) and n.exc is not None:
            target = n.exc.func if isinstance(n.exc, ast.Call) else n.exc
            if isinstance(target, ast.Name) and package_exception(func.__globals__.get(target.id)):
                names.add(target.id)
    return names


def resolve(name: str, func):
    """An exception named under Raises: in ``func``'s module, among the builtins, or by its full
    name (``hover_twin.sweep.dask_runner.ClusterRefused``)."""
    if name.startswith("hover_twin."):
        module, _, attr = name.rpartition(".")
        try:
            return getattr(importlib.import_module(module), attr, None)
        except ImportError:
            return None
    first, *rest = name.split(".")
    value = func.__globals__.get(first, getattr(builtins, first, None))
    for part in rest:
        value = getattr(value, part, None)
    return value


def check_function(func, where: str, *, method: bool = False) -> list[str]:
    func = getattr(func, "py_func", func)  # a numba dispatcher: its Python function
    doc = inspect.getdoc(func)
    if not doc:
        return [f"{where}: no docstring"]
    problems = []
    found = sections(func.__doc__)
    params = [p for i, p in enumerate(inspect.signature(func).parameters.values()) if not (method and i == 0)]
    documented = set(found.get("Args", []))
    missing = [p.name for p in params if p.name not in documented]
    if missing:
        problems.append(f"{where}: Args does not name {', '.join(missing)}")
    extra = documented - {p.name for p in params}
    if extra:
        problems.append(f"{where}: Args names {', '.join(sorted(extra))}, which it does not take")
    node = _function_node(func)
    own = list(_own_nodes(node))
    if any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in own):
        if "Yields" not in found:
            problems.append(f"{where}: yields, no Yields section")
    elif any(isinstance(n, ast.Return) and n.value is not None and not (isinstance(n.value, ast.Constant) and n.value.value is None) for n in own):
        if "Returns" not in found:
            problems.append(f"{where}: returns a value, no Returns section")
    for section in ("Returns", "Yields"):
        first = first_line(func.__doc__, section)
        if first is not None and NAMED_VALUE.match(first):
            problems.append(f"{where}: {section} begins {first[:30]!r}, which the site reads as a name or type")
    listed = found.get("Raises", [])
    for name in sorted(raised_package_errors(func) - {n.split(".")[-1] for n in listed}):
        problems.append(f"{where}: raises {name}, not under Raises")
    for name in listed:
        value = resolve(name, func)
        if not (isinstance(value, type) and issubclass(value, BaseException)):
            problems.append(f"{where}: Raises names {name}, not an exception it can see")
    return problems


def check_class(cls, where: str) -> list[str]:
    doc = cls.__dict__.get("__doc__")
    if not doc:
        return [f"{where}: no docstring"]
    problems = []
    found = sections(doc)
    if issubclass(cls, enum.Enum):
        fields = [m.name for m in cls]
    elif dataclasses.is_dataclass(cls):
        fields = [f.name for f in dataclasses.fields(cls) if f.init]
    elif issubclass(cls, tuple) and hasattr(cls, "_fields"):
        fields = list(cls._fields)
    else:
        fields = None
    if fields is not None:
        missing = [f for f in fields if f not in found.get("Attributes", [])]
        if missing:
            problems.append(f"{where}: Attributes does not name {', '.join(missing)}")
        post = cls.__dict__.get("__post_init__")
        if post is not None:
            listed = {n.split(".")[-1] for n in found.get("Raises", [])}
            problems += [f"{where}: raises {n}, not under Raises" for n in sorted(raised_package_errors(post) - listed)]
    elif "__init__" in cls.__dict__:
        init = cls.__dict__["__init__"]
        params = [p.name for p in list(inspect.signature(init).parameters.values())[1:]]
        missing = [p for p in params if p not in found.get("Args", [])]
        if missing:
            problems.append(f"{where}: Args does not name {', '.join(missing)}")
        listed = {n.split(".")[-1] for n in found.get("Raises", [])}
        problems += [f"{where}: raises {n}, not under Raises" for n in sorted(raised_package_errors(init) - listed)]
    for name, member in cls.__dict__.items():
        if name.startswith("_"):
            continue
        if isinstance(member, (property, types.FunctionType)) or hasattr(member, "func"):
            getter = member.fget if isinstance(member, property) else getattr(member, "func", member)
            if isinstance(member, types.FunctionType):
                problems += check_function(member, f"{where}.{name}", method=True)
            elif not inspect.getdoc(getter):
                problems.append(f"{where}.{name}: no docstring")
    return problems


def module_members(module: types.ModuleType) -> list[tuple[str, object]]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n, v in vars(module).items() if not n.startswith("_") and getattr(v, "__module__", None) == module.__name__]
    return [(n, getattr(module, n)) for n in names]


def public_objects() -> list[tuple[str, object]]:
    out = []
    for name, (module, _) in hover_twin._API.items():
        if module.startswith(LEFT_OUT):
            continue
        obj = getattr(hover_twin, name)
        out.append((name, obj))
        if isinstance(obj, types.ModuleType) and name in MEMBERS_CHECKED:
            for member, value in module_members(obj):
                if callable(value) and getattr(value, "__module__", "").startswith("hover_twin"):
                    out.append((f"{name}.{member}", value))
    return out


def problems_of(name: str, obj) -> list[str]:
    if isinstance(obj, types.ModuleType):
        return [] if (obj.__doc__ or "").strip() else [f"{name}: no module docstring"]
    if isinstance(obj, type):
        return check_class(obj, name)
    return check_function(obj, name)


@pytest.mark.parametrize("name, obj", public_objects(), ids=[n for n, _ in public_objects()])
def test_the_public_name_has_its_sections(name, obj):
    problems = problems_of(name, obj)
    assert not problems, "\n".join(problems)


def test_every_public_name_is_checked_but_the_parameter_tables():
    checked = {n for n, _ in public_objects() if "." not in n}
    left_out = {n for n, (m, _) in hover_twin._API.items() if m.startswith(LEFT_OUT)}
    assert checked | left_out == set(hover_twin.__all__) and not checked & left_out
    assert {"simulate", "SimResult", "run_sweep", "HoverEnv", "hil", "metrics"} <= checked


def test_the_rules_catch_a_missing_section():
    """The checks themselves, on docstrings that miss what they must have."""

    def f(a, b=1):
        """Does f.

        Args:
            a: the first.
        """
        if a:
            raise ConfigError("x")
        return a + b

    got = "\n".join(check_function(f, "f"))
    assert "Args does not name b" in got and "no Returns" in got and "raises ConfigError" in got

    def g(a):
        """Does g.

        Args:
            a (int): the first; a long
                description on two lines.
            c: not an argument.

        Returns:
            Its argument.

        Raises:
            NoSuchError: never.
        """
        return a

    def h():
        """Does h.

        Returns:
            (low, high): read as a type by the site.
        """
        return 1, 2

    assert "Returns begins" in "\n".join(check_function(h, "h"))
    got = "\n".join(check_function(g, "g"))
    assert "Args names c" in got and "NoSuchError" in got and "description" not in got
    assert sections(g.__doc__)["Args"] == ["a", "c"]


# ----------------------------------------------- exceptions raised through the functions called


def _log_without_references(tmp_path):
    """A log of measured angles and voltages only: nothing to replay in closed loop."""
    from hover_twin.logs import FlightLog

    n = 100
    return FlightLog(tmp_path / "log.csv", np.arange(n) * 0.002, np.full((n, 4), 2.0), np.zeros((n, 3)))


PROVOKED = [
    ("load_config", lambda tmp: hover_twin.load_config(tmp / "missing.toml"), "ConfigError"),
    ("build_config", lambda tmp: hover_twin.build_config({"plant": {"no_such_key": 1}}), "ConfigError"),
    ("run_sweep", lambda tmp: hover_twin.run_sweep(hover_twin.RunConfig(), ics="spiral"), "ConfigError"),
    ("SweepSettings", lambda tmp: hover_twin.SweepSettings(samples=0), "ParameterError"),
    ("record_run", lambda tmp: hover_twin.record_run(hover_twin.RunConfig(), connect="99999"), "RecordingError"),
    ("view", lambda tmp: hover_twin.view(tmp / "missing.rrd"), "RecordingError"),
    ("HoverEnv", lambda tmp: hover_twin.HoverEnv(tmp / "missing.toml"), "ConfigError"),
    ("HoverVectorEnv", lambda tmp: hover_twin.HoverVectorEnv(2, tmp / "missing.toml"), "ConfigError"),
    ("read_log", lambda tmp: hover_twin.read_log(tmp / "missing.csv"), "LogError"),
    ("read_quarc", lambda tmp: hover_twin.read_quarc(tmp / "missing"), "LogError"),
    ("identify_plant", lambda tmp: hover_twin.identify_plant(tmp / "missing.csv", hover_twin.RunConfig()), "LogError"),
    ("compare_log", lambda tmp: hover_twin.compare_log(_log_without_references(tmp), hover_twin.RunConfig()), "LogError"),
    ("hil.Client.start", lambda tmp: hover_twin.hil.connect("127.0.0.1:1", timeout_s=0.05).start(wait_s=0.2), "ServerSilent"),
]


@pytest.mark.parametrize("name, call, error", PROVOKED, ids=[p[0] for p in PROVOKED])
def test_the_exceptions_a_call_raises_are_under_raises(name, call, error, tmp_path):
    obj = hover_twin
    for part in name.split("."):
        obj = getattr(obj, part)
    doc = obj.__doc__ if not isinstance(obj, type) else obj.__dict__.get("__doc__")
    listed = {n.split(".")[-1] for n in sections(doc).get("Raises", [])}
    with pytest.raises(BaseException) as caught:
        call(tmp_path)
    assert type(caught.value).__name__ == error or error in {c.__name__ for c in type(caught.value).__mro__}, caught.value
    assert error in listed, f"{name} raises {error}, its Raises names {sorted(listed) or 'nothing'}"
