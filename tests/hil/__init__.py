"""Hardware-in-the-loop tests: ``ssmp plant`` and ``ssmp run`` as processes on real SocketCAN.

Run with ``pytest -m vcan`` where vcan0 exists, or anywhere through
``tools/vcan-run -- .venv/bin/pytest -m vcan`` (docs/hil.md).
"""
