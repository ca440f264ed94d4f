"""Every public function and method of the package has type hints on its parameters and its
return value (``__init__``'s return excepted): names that start with an underscore are private."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "nbdi"


def unannotated() -> list[str]:
    missing = []

    def visit(body: list, path: Path, prefix: str, in_class: bool) -> None:
        for node in body:
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                visit(node.body, path, f"{prefix}{node.name}.", True)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if node.name.startswith("_") and node.name not in ("__init__", "__call__"):
                    continue
                params = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
                if in_class and params and params[0].arg in ("self", "cls"):
                    params = params[1:]
                params += [a for a in (node.args.vararg, node.args.kwarg) if a is not None]
                bare = [a.arg for a in params if a.annotation is None]
                if node.returns is None and node.name != "__init__":
                    bare.append("return")
                if bare:
                    missing.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {prefix}{node.name}: "
                                   + ", ".join(bare))

    for path in sorted(PACKAGE.rglob("*.py")):
        visit(ast.parse(path.read_text()).body, path, "", False)
    return missing


def test_public_functions_have_type_hints():
    missing = unannotated()
    assert not missing, "public functions without type hints:\n" + "\n".join(missing)
