"""The generated law's output: a :class:`ControlOutput` whose rarely read vectors wait until read.

A tick of the generated law ends with plain floats.  The vectors every tick's consumers read —
``torque``, ``factitious`` and ``eta_error`` (the runtime loop and the run recorder) — are
made with the output, one small numpy array each.  The others — ``eta``, ``eta_ref`` and the
full ``dynamic`` command (with ``torque_unclipped`` and ``eta_ref_dot``) — are kept as the
law's floats and made on the first read of any of the three: the same numpy vectors (float64,
one dimension, body-frame units as :class:`~firmware_py.control.tracking.ControlOutput` says)
and the same :class:`~firmware_py.control.factitious.DynamicCommand`, sharing the output's own
``torque``, ``factitious``, ``eta_ref`` and ``eta_error`` arrays as the general law's does.

:class:`GeneratedControlOutput` is a :class:`ControlOutput` (frozen, the same fields, equal
repr, pickles and ``dataclasses.replace`` as the general law's output) with no slot of its own:
until the first read the three slots hold the floats as :data:`Pending`, a tuple ``(η, ηr, τ
unclipped, η̇r)`` of tuples of floats — a value none of the three fields ever has.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from firmware_py.control.factitious import DynamicCommand
from firmware_py.control.tracking import ControlOutput
from firmware_py.slot_constructor import slot_constructor

# (η, ηr, τ unclipped, η̇r): rad/s, rad/s, N·m, rad/s² — the floats of the vectors not yet made
Pending = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]

_array = np.array
_slot_eta, _slot_eta_ref, _slot_dynamic = (
    getattr(ControlOutput, name) for name in ("eta", "eta_ref", "dynamic")
)
_make_command = slot_constructor(DynamicCommand)


def _complete(output: ControlOutput, pending: Pending) -> None:
    """Make ``eta``, ``eta_ref`` and ``dynamic`` from ``pending`` and store them in the slots."""
    eta, eta_ref, torque_unclipped, eta_ref_dot = pending
    reference = _array(eta_ref)
    _slot_eta.__set__(output, _array(eta))
    _slot_eta_ref.__set__(output, reference)
    command = _make_command(
        output.torque,
        _array(torque_unclipped),
        output.saturated,
        output.factitious,
        reference,
        _array(eta_ref_dot),
        output.eta_error,
    )
    _slot_dynamic.__set__(output, command)


def _made_when_read(slot: Any) -> property:
    """The field stored in ``slot`` (the dataclass's member descriptor), made on first read."""
    read_slot, write_slot = slot.__get__, slot.__set__

    def read(output: ControlOutput) -> Any:
        value = read_slot(output)
        if value.__class__ is tuple:
            _complete(output, value)
            value = read_slot(output)
        return value

    # the setter is the slot's own: what the dataclass's __init__ and unpickling store through
    return property(read, write_slot, doc=f"{slot.__name__} (made on first read)")


class GeneratedControlOutput(ControlOutput):
    """:class:`ControlOutput` of the generated law (see the module doc)."""

    __slots__ = ()
    eta = _made_when_read(_slot_eta)
    eta_ref = _made_when_read(_slot_eta_ref)
    dynamic = _made_when_read(_slot_dynamic)
