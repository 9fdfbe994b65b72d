"""The generated law's output: a :class:`ControlOutput` whose rarely read fields wait until read.

A tick of the generated law ends with plain floats.  The vectors every tick's consumers read —
``torque``, ``factitious`` and ``eta_error`` (the runtime loop and the run recorder) — are
made with the output, one small numpy array each.  The others — ``eta``, ``eta_ref``, the
full ``dynamic`` command (with ``torque_unclipped`` and ``eta_ref_dot``) and the ``kinematic``
reference — are kept as the law's floats and made on the first read of any of the four: the
same numpy vectors (float64, one dimension, body-frame units as
:class:`~firmware_py.control.tracking.ControlOutput` says), the same
:class:`~firmware_py.control.factitious.DynamicCommand` (sharing the output's own ``torque``,
``factitious``, ``eta_ref`` and ``eta_error`` arrays, as the general law's does) and the same
:class:`~firmware_py.control.samson.UnicycleReference`.

:class:`GeneratedControlOutput` is a :class:`ControlOutput` (frozen, the same fields, equal
repr, pickles and ``dataclasses.replace`` as the general law's output) with no slot of its own:
until the first read the four slots hold the same :data:`Pending` tuple ``(complete, floats…)``
— a value none of the four fields ever has — and ``complete(output, pending)``, generated with
the step (:func:`~firmware_py.control.generated_tick.compile_controller`), stores the made
fields in the slots.
"""

from __future__ import annotations

from typing import Any

from firmware_py.control.tracking import ControlOutput

# (complete, the law's floats…): complete(output, pending) stores the four fields in the slots
Pending = tuple[Any, ...]

LAZY_FIELDS = ("eta", "eta_ref", "dynamic", "kinematic")
# their slots in ControlOutput (member descriptors: get and set the stored value)
SLOTS = {name: getattr(ControlOutput, name) for name in LAZY_FIELDS}


def _made_when_read(slot: Any) -> property:
    """The field stored in ``slot`` (the dataclass's member descriptor), made on first read."""
    read_slot, write_slot = slot.__get__, slot.__set__

    def read(output: ControlOutput) -> Any:
        value = read_slot(output)
        if value.__class__ is tuple:
            value[0](output, value)
            value = read_slot(output)
        return value

    # the setter is the slot's own: what the dataclass's __init__ and unpickling store through
    return property(read, write_slot, doc=f"{slot.__name__} (made on first read)")


class GeneratedControlOutput(ControlOutput):
    """:class:`ControlOutput` of the generated law (see the module doc)."""

    __slots__ = ()
    eta = _made_when_read(SLOTS["eta"])
    eta_ref = _made_when_read(SLOTS["eta_ref"])
    dynamic = _made_when_read(SLOTS["dynamic"])
    kinematic = _made_when_read(SLOTS["kinematic"])
