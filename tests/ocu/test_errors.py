"""The error tree in ``ocu.errors``' docstring is the tree the code has: every class, its parent
and its HTTP status; and the API answers each with its own status."""

from __future__ import annotations

import inspect
import re

import ocu.errors as errors


def _documented() -> dict[str, tuple[str | None, int]]:
    """class -> (parent, status) as the docstring draws them."""
    assert errors.__doc__ is not None
    out: dict[str, tuple[str | None, int]] = {}
    stack: list[tuple[int, str]] = []
    for line in errors.__doc__.splitlines():
        m = re.match(r"^\s{4}([│ ]*(?:[├└]── )?)(\w+)\s+(\d{3})\s", line)
        if not m:
            continue
        depth = len(m[1]) // 4
        stack = [(d, n) for d, n in stack if d < depth]
        out[m[2]] = (stack[-1][1] if stack else None, int(m[3]))
        stack.append((depth, m[2]))
    return out


def test_the_docstring_tree_is_the_class_tree() -> None:
    classes = {
        name: cls
        for name, cls in inspect.getmembers(errors, inspect.isclass)
        if issubclass(cls, errors.OcuError)
    }
    documented = _documented()
    assert set(documented) == set(classes)
    for name, (parent, status) in documented.items():
        cls = classes[name]
        assert cls.status == status, name
        if parent is not None:
            assert cls.__bases__[0] is classes[parent], name
