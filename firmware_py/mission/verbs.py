"""The verbs of the mission socket's protocol, in a module of their own so that the
command-line client (``ssmp ctl``) can check them without importing the trajectory code."""

VERBS = ("load", "start", "pause", "resume", "stop", "status", "reset")
