"""One error hierarchy per package (STYLE.md "Errors"): a root in each errors.py,
every other class under it and under the builtin a caller catches, and no
exception class name defined twice in the source tree."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path
from types import ModuleType

import pytest

import lpre_controller.errors
import lpre_plant.errors
import lpre_preproc.errors

SRC = Path(__file__).resolve().parents[2] / "src"
ROOTS = [
    (lpre_plant.errors, lpre_plant.errors.LprePlantError),
    (lpre_controller.errors, lpre_controller.errors.LpreControllerError),
    (lpre_preproc.errors, lpre_preproc.errors.LprePreprocError),
]
BUILTINS = (ValueError, TypeError, RuntimeError)


def _defined_exceptions(module: ModuleType) -> set[str]:
    return {name for name, obj in vars(module).items()
            if inspect.isclass(obj) and issubclass(obj, BaseException)
            and obj.__module__ == module.__name__}


@pytest.mark.parametrize(("module", "root"), ROOTS, ids=[m.__name__ for m, _ in ROOTS])
def test_each_errors_module_has_one_root_and_builtin_leaves(module, root):
    assert root.__bases__ == (Exception,)
    assert set(module.__all__) == _defined_exceptions(module)  # all exported, nothing else
    for name in module.__all__:
        cls = getattr(module, name)
        if cls is not root:
            assert issubclass(cls, root), name
            assert issubclass(cls, BUILTINS), f"{name} subclasses none of {BUILTINS}"


def _is_exception(node: ast.ClassDef) -> bool:
    """Named like one, or derived from a class named like one."""
    bases = [b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases]
    return any(name.endswith(("Error", "Exception")) for name in [node.name, *bases])


def test_no_exception_class_name_is_defined_twice():
    where: dict[str, list[str]] = {}
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and _is_exception(node):
                where.setdefault(node.name, []).append(str(path.relative_to(SRC)))
    twice = {name: files for name, files in where.items() if len(files) > 1}
    assert not twice
