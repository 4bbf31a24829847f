"""The controller process: the control code under test, talking MAVLink to the vehicle.

``node.CompanionNode`` is sans-IO (MAVLink messages in, messages out, time injected);
``process.CompanionProcess`` gives it a link (any pymavlink-style connection string) and a loop.
"""
