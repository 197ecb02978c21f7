"""Health checks of the links (``tactcal doctor``), callable without the command line.

:func:`tactcal.health.robot.check_robot` and :func:`tactcal.health.sensor.check_sensor` open a
device through the registry, watch it without moving anything and return typed results: the
measured figures as fields, and one :class:`~tactcal.health.check.Check` per judgement (its
name, ok/warn/fail, and the advice). ``as_dict()`` gives the JSON ``doctor --json`` prints.
"""
