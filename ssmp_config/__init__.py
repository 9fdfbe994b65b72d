"""The shipped configuration files and the DBC, installed as the ``ssmp_config`` package data
(``importlib.resources.files("ssmp_config")``), so an installed ``ssmp`` finds them anywhere."""
