"""Missions as the project reads them: ``items`` (MAVLink mission items, checked), ``files``
(QGC ``.plan`` and ``QGC WPL 110``), ``geo`` (home and the local NED frame), ``budget`` (how long
a mission may take), ``plans/`` (the four thesis trajectories shipped with the package)."""
