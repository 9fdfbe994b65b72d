"""Book-keeping for the tests' python-can bus doubles (``ScriptedBus``, ``SocketBackedBus``,
``FakeBus``): each registers itself in :data:`OPEN_TEST_BUSES` when built, and the autouse
fixture in ``conftest.py`` shuts down whatever a test left open after it — so python-can never
logs "was not properly shut down" at interpreter exit, after pytest's closing summary line."""

from __future__ import annotations

import can

OPEN_TEST_BUSES: list[can.BusABC] = []
