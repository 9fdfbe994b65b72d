"""Fast positional constructors for the frozen slots dataclasses built on a hot path.

A frozen dataclass's ``__init__`` stores every field with ``object.__setattr__``; storing through
the slot descriptors' own ``__set__`` costs about half as much.  Used for the objects a tick
builds anyway (the controller's output and state, the estimator's counter snapshot), where the
difference is a few µs per tick.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import MISSING
from typing import Any, TypeVar

T = TypeVar("T")


def slot_constructor(cls: type[T]) -> Callable[..., T]:
    """A constructor of the frozen slots dataclass ``cls`` that stores each field through its
    slot descriptor.

    The dataclass ``__init__`` of a frozen class stores every field with ``object.__setattr__``
    (about twice the cost of the descriptor's own ``__set__``).  Fields are passed by position
    (declaration order) or by name; a field's plain default applies when it is left out.
    Classes with a ``__post_init__`` (it would be skipped) or a ``default_factory`` field are
    refused.
    """
    fields = cls.__dataclass_fields__  # type: ignore[attr-defined]
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__: use its own constructor")
    namespace: dict[str, Any] = {"new": object.__new__, "cls": cls}
    parameters = []
    for name, spec in fields.items():
        if spec.default_factory is not MISSING:
            raise TypeError(f"{cls.__name__}.{name} has a default_factory: use its own constructor")
        namespace[f"set_{name}"] = cls.__dict__[name].__set__
        if spec.default is MISSING:
            parameters.append(name)
        else:
            namespace[f"default_{name}"] = spec.default
            parameters.append(f"{name}=default_{name}")
    body = [f"def make({', '.join(parameters)}):", "    obj = new(cls)"]
    body += [f"    set_{name}(obj, {name})" for name in fields]
    body.append("    return obj")
    exec(compile("\n".join(body) + "\n", f"<constructor of {cls.__name__}>", "exec"), namespace)
    return namespace["make"]
