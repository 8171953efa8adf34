"""No function, class or method the package defines is unused.

Every module-level function and class of ``hover_twin/``, and every method of its classes (dunder
methods aside: Python calls them), must be referenced somewhere in the package, in ``scripts/`` or
in the documentation, other than by its own definition:

- in Python: a name or an attribute (``f(...)``, ``module.f``), an imported name, or a string
  that is nothing but a (dotted) name or an entry point (``__all__`` entries, the lazy-name tables
  of ``hover_twin._lazy``, Gymnasium's ``"hover_twin.env.hover_env:HoverEnv"``); a docstring does
  not count (it describes, it does not use), nor does the definition's own body (recursion);
- in ``docs/*.md``: a name inside code (a ```` `span` ````, a fenced block or a ``:::`` directive).

Names match by identifier, not by resolved object: a dead function that shares its name with a
used one elsewhere passes (a method is used by any ``.name``). A name only the tests use counts as
unused unless :data:`EXCEPTIONS` names it, by its qualified name (so that it survives a move to
another module), with its reason.
"""

from __future__ import annotations

import ast
import re
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "hover_twin"
IDENT = re.compile(r"[A-Za-z_]\w*")
NAME_STRING = re.compile(r"[A-Za-z_][\w.]*(:[A-Za-z_][\w.]*)?")  # "simulate", "hover_twin.env.hover_env:HoverEnv"
CODE = re.compile(r"^```.*?^```|`[^`\n]+`|^::: \S+", re.S | re.M)

# qualified name: why a definition nothing but the tests uses stays. Keep this short: it is merged
# with code that moves; a reason must hold wherever the name goes.
EXCEPTIONS: dict[str, str] = {
    # the LQR design's figures, which the documentation quotes and the tests check
    "closed_loop_poles": "the closed loop's poles, quoted by docs/controllers.md",
    "riccati_solution": "P, checked against the Riccati equation",
    "twin_input_matrix": "B in the twin's coordinates, checked against MuJoCo's model",
    # the public result types' own attributes (their classes are in hover_twin.__all__)
    "SimResult.rotor_angle_rad": "a column of the result, as its other columns",
    "SimResult.rotor_speed_rad_s": "a column of the result, as its other columns",
    # called by a framework by name
    "HoverVectorEnv.close_extras": "Gymnasium's VectorEnv.close calls it",
    # in hover_twin/params.py, which the move of the parameter tables rewrites: for it to settle
    "mass_matrix_inertia": "the inertia a test holds MuJoCo's mass matrix against",
    "PlantParams.ideal_thrust_curve": "used by no code, only asserted by a test: to go with the move",
}


FUNCTIONS = (ast.FunctionDef, ast.AsyncFunctionDef)


def definitions() -> list[tuple[str, str, int]]:
    """(file, qualified name, line) of every module-level function and class of the package and
    of every method of its classes but the dunder ones."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        file = path.relative_to(ROOT).as_posix()
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, (*FUNCTIONS, ast.ClassDef)):
                out.append((file, node.name, node.lineno))
            if isinstance(node, ast.ClassDef):
                for m in node.body:
                    if isinstance(m, FUNCTIONS) and not (m.name.startswith("__") and m.name.endswith("__")):
                        out.append((file, f"{node.name}.{m.name}", m.lineno))
    return out


def docstring_nodes(tree: ast.AST) -> set[int]:
    kinds = (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
    return {
        id(n.body[0].value)
        for n in ast.walk(tree)
        if isinstance(n, kinds) and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)
    }


def python_references(text: str) -> Counter:
    """The names a module's code uses, each top-level definition's own name left out of its own body."""
    tree = ast.parse(text)
    docs = docstring_nodes(tree)
    used: Counter = Counter()

    def visit(node: ast.AST, own: str | None) -> None:
        for child in ast.iter_child_nodes(node):
            names: list[str] = []
            if isinstance(child, ast.Name):
                names = [child.id]
            elif isinstance(child, ast.Attribute):
                names = [child.attr]
            elif isinstance(child, ast.alias):
                names = [child.name.split(".")[-1], *child.name.split(".")]
            elif isinstance(child, ast.Constant) and isinstance(child.value, str) and id(child) not in docs:
                if NAME_STRING.fullmatch(child.value):
                    names = IDENT.findall(child.value)
            used.update(n for n in names if n != own)
            visit(child, own)

    for node in tree.body:
        own = node.name if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) else None
        visit(node, own)
    return used


def references() -> Counter:
    used: Counter = Counter()
    for path in [*sorted(PACKAGE.rglob("*.py")), *sorted((ROOT / "scripts").rglob("*.py"))]:
        used += python_references(path.read_text())
    for path in sorted((ROOT / "docs").rglob("*.md")):
        for code in CODE.findall(path.read_text()):
            used.update(IDENT.findall(code))
    return used


def test_no_function_or_class_of_the_package_is_unused():
    used = references()
    unused = [f"{file}:{line}: {name}" for file, name, line in definitions() if not used[name.split(".")[-1]] and name not in EXCEPTIONS]
    assert not unused, "defined but used nowhere (the tests aside):\n" + "\n".join(unused)


def test_every_exception_is_still_needed():
    """An exception whose definition went, or which the package came to use, is struck off."""
    defined = {name for _, name, _ in definitions()}
    used = references()
    for name, why in EXCEPTIONS.items():
        assert name in defined, f"{name}: no longer defined ({why}); strike it off EXCEPTIONS"
        assert not used[name.split(".")[-1]], f"{name}: used now; strike it off EXCEPTIONS"


def test_the_scan_sees_a_use(tmp_path):
    """The rules themselves: which uses count."""
    text = '''
"""Module docstring naming dead_in_docstring."""
from .x import imported_name
__all__ = ["listed_name"]
TABLE = {"a": ("hover_twin.m", "lazy_name"), "b": "pkg.mod:EntryName"}
MESSAGE = "a sentence naming dead_in_message"

def recursive(n):
    """Calls recursive."""
    return recursive(n - 1)

def caller():
    return helper() + module.attribute_name
'''
    used = python_references(text)
    for name in ("imported_name", "listed_name", "lazy_name", "EntryName", "helper", "attribute_name"):
        assert used[name], name
    for name in ("dead_in_docstring", "dead_in_message", "recursive"):
        assert not used[name], name
