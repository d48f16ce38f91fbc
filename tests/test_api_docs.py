"""The public API's docstrings in one style: Google's Args/Returns, as IDEs and Sphinx show them.

The public API is every name in a module's ``__all__`` and the public methods of those
classes. A function or method of it that takes arguments documents them in an ``Args:``
section; one that returns something says what in ``Returns:``.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import textwrap
from collections.abc import Callable, Iterator
from typing import Any

import swarmsearch_env


def public_callables() -> Iterator[tuple[str, Callable[..., Any]]]:
    """(name, function) of the public API, each once."""
    modules = [swarmsearch_env] + [importlib.import_module(m.name) for m in pkgutil.walk_packages(
        swarmsearch_env.__path__, "swarmsearch_env.")]
    seen: set[int] = set()
    for module in modules:
        for name in getattr(module, "__all__", []):
            obj = getattr(module, name, None)
            if obj is None or id(obj) in seen:
                continue
            seen.add(id(obj))
            if inspect.isclass(obj):
                init = vars(obj).get("__init__")
                if inspect.isfunction(init) and not (hasattr(obj, "__dataclass_fields__")
                                                     or getattr(obj, "_is_protocol", False)):
                    yield f"{name}.__init__", init
                for attr, value in vars(obj).items():
                    if not attr.startswith("_") and inspect.isfunction(value) and (
                            id(value) not in seen):
                        seen.add(id(value))
                        yield f"{name}.{attr}", value
            elif inspect.isfunction(obj):
                yield name, obj


def returns_a_value(function: Callable[..., Any]) -> bool:
    """Whether the function's own body has a ``return`` with a value (not in nested defs)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    except (OSError, TypeError, SyntaxError):
        return False
    body = tree.body[0]

    def walk(node: ast.AST) -> Iterator[ast.AST]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda,
                                  ast.ClassDef)):
                continue
            yield child
            yield from walk(child)

    return any(isinstance(n, ast.Return) and n.value is not None
               and not (isinstance(n.value, ast.Constant) and n.value.value is None)
               for n in walk(body))


def test_the_public_api_has_args_and_returns_sections() -> None:
    missing_args, missing_returns = [], []
    count = 0
    for name, function in public_callables():
        count += 1
        try:
            params = [p for p in inspect.signature(function).parameters if p not in ("self",
                                                                                     "cls")]
        except (TypeError, ValueError):
            continue
        doc = inspect.getdoc(function) or ""
        if params and "Args:" not in doc:
            missing_args.append(name)
        if returns_a_value(function) and "Returns:" not in doc and "Yields:" not in doc:
            missing_returns.append(name)
    assert count > 200  # the walk found the API
    assert not missing_args, f"no Args: section: {missing_args}"
    assert not missing_returns, f"returns a value, no Returns: section: {missing_returns}"
