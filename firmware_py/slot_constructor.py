"""Fast positional constructors for the frozen slots dataclasses built on a hot path.

A frozen dataclass's ``__init__`` stores every field with ``object.__setattr__``. The
constructor here fills an instance of a plain twin class with the same slots (a plain attribute
store, no frozen check) and then gives it the dataclass as its class: the object is the same
(its type, fields, equality, hash and immutability are the dataclass's), at about a quarter of
the ``__init__`` cost. Where the layout does not allow that (slots inherited from a base
dataclass), each field is stored through its slot descriptor's own ``__set__`` (half the cost).
Used for the objects a tick builds anyway (the trajectory sample, the controller's output and
state, the estimator's readings and counter snapshot), where the difference is µs per tick.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import MISSING
from typing import Any, TypeVar

T = TypeVar("T")


def _layout(cls: type) -> tuple[str, ...]:
    """The slots of ``cls``'s instances, the bases' first (a subclass may add none)."""
    return tuple(name for k in reversed(cls.__mro__) for name in k.__dict__.get("__slots__", ()))


def _twin(cls: type) -> type | None:
    """A plain class whose instances may become ``cls`` instances by ``__class__`` assignment
    (the same slots, in the same order, on ``object``), or None if CPython refuses the layout."""
    twin = type(f"_{cls.__name__}Builder", (), {"__slots__": _layout(cls)})
    try:
        twin().__class__ = cls
    except TypeError:
        return None
    return twin


def slot_constructor(cls: type[T]) -> Callable[..., T]:
    """A constructor of the frozen slots dataclass ``cls`` (see the module doc).

    Fields are passed by position (declaration order) or by name; a field's plain default
    applies when it is left out. Classes with a ``__post_init__`` (it would be skipped) or a
    ``default_factory`` field are refused.
    """
    fields = cls.__dataclass_fields__  # type: ignore[attr-defined]
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__: use its own constructor")
    twin = _twin(cls) if tuple(fields) == _layout(cls) else None
    namespace: dict[str, Any] = {"new": object.__new__, "cls": cls, "twin": twin}
    parameters = []
    for name, spec in fields.items():
        if spec.default_factory is not MISSING:
            raise TypeError(f"{cls.__name__}.{name} has a default_factory: use its own constructor")
        namespace[f"set_{name}"] = getattr(cls, name).__set__  # the slot (maybe a base's)
        if spec.default is MISSING:
            parameters.append(name)
        else:
            namespace[f"default_{name}"] = spec.default
            parameters.append(f"{name}=default_{name}")
    body = [f"def make({', '.join(parameters)}):"]
    if twin is not None:
        body += ["    obj = twin()"] + [f"    obj.{name} = {name}" for name in fields]
        body.append("    obj.__class__ = cls")
    else:
        body += ["    obj = new(cls)"] + [f"    set_{name}(obj, {name})" for name in fields]
    body.append("    return obj")
    exec(compile("\n".join(body) + "\n", f"<constructor of {cls.__name__}>", "exec"), namespace)
    return namespace["make"]
