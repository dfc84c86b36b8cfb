"""The type stubs ship with the package and describe what the module has."""

import ast
import pathlib

import cuniform
from cuniform import _core


def test_stubs_ship_and_match_the_module():
    pkg = pathlib.Path(cuniform.__file__).parent
    assert (pkg / "py.typed").exists()
    tree = ast.parse((pkg / "_core.pyi").read_text())
    names = 0
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            assert hasattr(_core, node.name), node.name
            names += 1
        elif isinstance(node, ast.ClassDef):
            cls = getattr(_core, node.name)
            for item in node.body:
                if isinstance(item, ast.FunctionDef) and item.name != "__init__":
                    assert hasattr(cls, item.name), f"{node.name}.{item.name}"
                    names += 1
    assert names > 40
    # Every public class and function has a docstring.
    for name in cuniform.__all__:
        obj = getattr(cuniform, name)
        if callable(obj):
            assert obj.__doc__, name
